// C++ engine tests that run without Python (cmake -DEDMD_CXX_TESTS=ON; ctest).
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include <limits>
#include <random>
#include <vector>

#include "calendar.h"
#include "engine.h"

#define CHECK(cond) do { if (!(cond)) { std::printf("FAIL %s:%d %s\n", __FILE__, __LINE__, #cond); std::exit(1); } } while (0)

int main() {
    using namespace edmd;
    {  // one elastic sphere on the wall: energy conserved, period 2 sqrt(2h/g)
        double pos[3] = {0.5, 0.5, 2.5}, vel[3] = {0, 0, 0};
        Restitution r;
        Engine e(1, pos, vel, Box{2.0, 2.0, 0.0, true}, 1.0, r, 0.0, nullptr, false);
        double e0 = e.kinetic_energy() + e.potential_energy();
        double period = 2.0 * std::sqrt(2.0 * 2.0);
        e.advance(1000.0 * period, 100000);
        CHECK(e.counts().wall == 1000 || e.counts().wall == 999 || e.counts().wall == 1001);
        CHECK(std::fabs(e.kinetic_energy() + e.potential_energy() - e0) < 1e-12 * e0);
    }
    {  // head-on pair, constant e: v' = -e v in the centre-of-mass frame
        double pos[6] = {1.0, 2.0, 2.0, 3.0, 2.0, 2.0}, vel[6] = {1.0, 0, 0, -1.0, 0, 0};
        Restitution r; r.e = 0.5;
        Engine e(2, pos, vel, Box{8.0, 8.0, 8.0, false}, 0.0, r, 0.0, nullptr, false);
        e.advance(2.0, 1000);
        double v[6];
        e.copy_velocities(v);
        CHECK(std::fabs(v[0] + 0.5) < 1e-14 && std::fabs(v[3] - 0.5) < 1e-14);
        CHECK(e.counts().pair == 1);
    }
    {  // the calendar against a brute-force minimum of (key, index): random re-keying with
       // ties, infinite keys, keys far beyond the ring and a quiet gap that forces a resize
        const double inf = std::numeric_limits<double>::infinity();
        const int n = 500;
        std::mt19937_64 rng(7);
        std::uniform_real_distribution<double> u(0.0, 1.0);
        Calendar cal;
        std::vector<double> key(n);
        cal.begin(n);
        for (int i = 0; i < n; ++i) cal.set(i, key[i] = u(rng));
        cal.finish(0.0);
        double now = 0.0;
        int steps = 0;
        for (int step = 0; step < 200000; ++step, ++steps) {
            int best = 0;
            for (int i = 1; i < n; ++i)
                if (key[i] < key[best] || (key[i] == key[best] && i < best)) best = i;
            CHECK(cal.top() == best);
            if (key[best] == inf) break;
            now = key[best];
            double r = u(rng), next;
            if (r < 0.01) next = inf;                                   // nothing ahead
            else if (r < 0.02) next = now + 1e6 * u(rng);               // far beyond the ring
            else if (r < 0.05) next = now;                              // a tie at once
            else next = now + 0.01 * u(rng);
            cal.set(best, key[best] = next);
            if (step == 100000)  // a quiet gap: every event far beyond the ring
                for (int i = 0; i < n; ++i) cal.set(i, key[i] = now + 1e4 * (1.0 + u(rng)));
            if (r < 0.2) {  // a partner re-keyed too, possibly earlier than its old key
                int j = static_cast<int>(u(rng) * n);
                double kj = u(rng) < 0.5 ? now + 0.01 * u(rng) : key[j];
                cal.set(j, key[j] = std::max(kj, now));
            }
        }
        CHECK(steps == 200000 && now > 1e4);  // the whole run, through the quiet gap
    }
    std::printf("edmd C++ tests passed\n");
    return 0;
}
