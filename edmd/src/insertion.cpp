// Random sequential insertion in a periodic cube, with a cell grid for overlap checks.
#include <cmath>
#include <sstream>
#include <vector>

#include "engine.h"

namespace edmd {

namespace {
// xoshiro256** seeded through splitmix64: portable, so a seed gives the same bed on any machine.
struct Xoshiro {
    std::uint64_t s[4];
    explicit Xoshiro(std::uint64_t seed) {
        for (auto& w : s) {
            seed += 0x9e3779b97f4a7c15ULL;
            std::uint64_t z = seed;
            z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
            z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
            w = z ^ (z >> 31);
        }
    }
    static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
    std::uint64_t next() {
        std::uint64_t r = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
        s[2] ^= s[0]; s[3] ^= s[1]; s[1] ^= s[2]; s[0] ^= s[3]; s[2] ^= t; s[3] = rotl(s[3], 45);
        return r;
    }
    double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
};
}  // namespace

void random_insertion(std::size_t n, double l, std::uint64_t seed, std::uint64_t max_attempts, double* out) {
    int nc = static_cast<int>(std::floor(l / 1.000001));
    if (nc < 3) nc = 1;  // fewer than 3 cells would alias the 27-cell stencil
    double w = l / nc;
    std::vector<std::vector<int>> cells(static_cast<std::size_t>(nc) * nc * nc);
    Xoshiro rng(seed);
    std::size_t placed = 0;
    std::uint64_t attempts = 0;
    auto cell = [&](double x) { return std::min(nc - 1, static_cast<int>(x / w)); };
    while (placed < n) {
        if (attempts++ >= max_attempts) {
            std::ostringstream s;
            s << "random insertion placed only " << placed << " of " << n << " spheres in "
              << max_attempts << " attempts (packing fraction reached "
              << placed * M_PI / 6.0 / (l * l * l) << ")";
            throw std::runtime_error(s.str());
        }
        double x = rng.uniform() * l, y = rng.uniform() * l, z = rng.uniform() * l;
        int cx = cell(x), cy = cell(y), cz = cell(z);
        bool ok = true;
        int span = nc == 1 ? 0 : 1;
        for (int a = -span; a <= span && ok; ++a)
            for (int b = -span; b <= span && ok; ++b)
                for (int c = -span; c <= span && ok; ++c) {
                    int k = (((cz + a + nc) % nc) * nc + (cy + b + nc) % nc) * nc + (cx + c + nc) % nc;
                    for (int j : cells[k]) {
                        double dx = out[3 * j] - x, dy = out[3 * j + 1] - y, dz = out[3 * j + 2] - z;
                        dx -= l * std::nearbyint(dx / l);
                        dy -= l * std::nearbyint(dy / l);
                        dz -= l * std::nearbyint(dz / l);
                        if (dx * dx + dy * dy + dz * dz < 1.0) { ok = false; break; }
                    }
                }
        if (!ok) continue;
        out[3 * placed] = x; out[3 * placed + 1] = y; out[3 * placed + 2] = z;
        cells[(cz * nc + cy) * nc + cx].push_back(static_cast<int>(placed));
        ++placed;
    }
}

}  // namespace edmd
