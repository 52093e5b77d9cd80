// C++ engine tests that run without Python (cmake -DEDMD_CXX_TESTS=ON; ctest).
#include <cmath>
#include <cstdio>
#include <cstdlib>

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
    std::printf("edmd C++ tests passed\n");
    return 0;
}
