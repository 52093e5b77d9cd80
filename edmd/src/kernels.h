// Event-time kernels: when sphere i next meets a sphere, the wall or a cell (or list) boundary.
// Every predicted time is a function of the spheres' own states (engine.h). A header, included
// by engine.cpp alone (whose predict() instantiates one kernel per mode), so that the hot pair
// kernel inlines into each of its loops.
#pragma once

#include <algorithm>
#include <cmath>

#include "engine.h"
#include "geometry.h"

namespace edmd {
using namespace detail;


// ---- event prediction: small free functions of the particles' own states ----

// The images of one pair a kernel tries: the nearest one (mx, my, mz) with >= 4 cells per
// axis; with fewer (small boxes, the all-pairs reference) those within two box lengths too
// (see pair_event). One place for both kernels.
template <int M, class F>
EDMD_INLINE void Engine::each_image(const Frame& f, double dx, double dy, double dz, double mx, double my,
                                    double mz, F&& image) const {
    constexpr bool kWall = M & kModeWall, kImages = M & kModeImages;
    if constexpr (!kImages) {
        image(dx - f.lx * mx, dy - f.ly * my, kWall ? dz : dz - f.lz * mz);
    } else {
        const int rx = ncx_ >= kOneImageCells ? 0 : 2, ry = ncy_ >= kOneImageCells ? 0 : 2;
        const int rz = (kWall || ncz_ >= kOneImageCells) ? 0 : 2;
        for (int ox = -rx; ox <= rx; ++ox)
            for (int oy = -ry; oy <= ry; ++oy)
                for (int oz = -rz; oz <= rz; ++oz)
                    image(dx - f.lx * (mx + ox), dy - f.ly * (my + oy), kWall ? dz : dz - f.lz * (mz + oz));
    }
}

template <int M>
EDMD_INLINE void Engine::pair_event(const Frame& f, const Particle& a, int j, Best& best, const Neighbour* nb) const {
    constexpr bool kGravity = M & kModeGravity, kWall = M & kModeWall;
    constexpr bool kCurrent = M & kModeCurrent, kLists = M & kModeLists;
    const Particle& b = p_[j];
    // Both states are carried to the later clock: the earlier sphere E flies to the later
    // one's clock and dx = s ((E + flight) - L) with s = +1 when E is b. Negating a difference
    // is exact, so this is bitwise (b_flown - a) or (b - a_flown), without a branch on clocks.
    // When a is current (a.t == f.time: after its own collision) b is never the later one, so
    // s = 1 and the nearest-image flight below is zero: the same bits, fewer operations.
    double tr, dx, dy, dz, dvz;
    if constexpr (kCurrent) {
        tr = a.t;
        const double d = a.t - b.t;
        dx = (b.x + b.vx * d) - a.x;
        dy = (b.y + b.vy * d) - a.y;
        if constexpr (kGravity) {
            dz = (b.z + (b.vz - 0.5 * f.g * d) * d) - a.z;
            dvz = (b.vz - f.g * d) - a.vz;
        } else {
            dz = (b.z + b.vz * d) - a.z;
            dvz = b.vz - a.vz;
        }
    } else {
        const bool b_older = b.t <= a.t;
        const Particle& e = b_older ? b : a;
        const Particle& l = b_older ? a : b;
        const double s = b_older ? 1.0 : -1.0;
        tr = l.t;
        const double d = l.t - e.t;
        dx = s * ((e.x + e.vx * d) - l.x);
        dy = s * ((e.y + e.vy * d) - l.y);
        if constexpr (kGravity) {
            dz = s * ((e.z + (e.vz - 0.5 * f.g * d) * d) - l.z);
            dvz = s * ((e.vz - f.g * d) - l.vz);
        } else {
            dz = s * ((e.z + e.vz * d) - l.z);
            dvz = b.vz - a.vz;
        }
    }
    const double dvx = b.vx - a.vx, dvy = b.vy - a.vy;
    // The image is the nearest one now (not at tr: the states may be old and the spheres
    // may have crossed the box since). With >= 4 cells along an axis a neighbour has only
    // that image in reach until the next crossing re-predicts; with one cell (small boxes,
    // the all-pairs reference) a crossing event every box length re-predicts, and the
    // images within two box lengths cover every approach until then.
    double mx, my, mz;
    if constexpr (kLists) {
        mx = nb->mx, my = nb->my, mz = nb->mz;
    } else if constexpr (kCurrent) {
        mx = round_nearest(dx * f.inv_lx);
        my = round_nearest(dy * f.inv_ly);
        mz = kWall ? 0.0 : round_nearest(dz * f.inv_lz);
    } else {
        const double tn = std::max(tr, f.time) - tr;
        mx = round_nearest((dx + dvx * tn) * f.inv_lx);
        my = round_nearest((dy + dvy * tn) * f.inv_ly);
        mz = kWall ? 0.0 : round_nearest((dz + dvz * tn) * f.inv_lz);
    }
    const double v2 = dvx * dvx + dvy * dvy + dvz * dvz;
    auto image = [&](double ex, double ey, double ez) {
        const double bb = ex * dvx + ey * dvy + ez * dvz;
        const double c = ex * ex + ey * ey + ez * ez - 1.0;
        // Branch-free: whether a candidate approaches, and whether it then meets or misses,
        // follows no pattern a branch predictor can learn, so every candidate takes the same
        // path and selects keep the real events, with roots bitwise the branchy ones'.
        // c <= 0 (overlapping by rounding and approaching) collides at once; bb >= 0
        // (receding or at rest) never does, even if overlapping; disc < 0 misses.
        const double disc = bb * bb - v2 * c;
        const double root = tr + c / (-bb + sqrt_clamped(disc));
        const bool hit = (bb < 0.0) & ((c <= 0.0) | (disc >= 0.0));
        double t = std::max(c <= 0.0 ? tr : root, f.time);
        t = hit ? t : kInf;
        const bool better = t < best.t;
        best.t = better ? t : best.t;
        best.j = better ? j : best.j;
    };
    each_image<M>(f, dx, dy, dz, mx, my, mz, image);
}

#if EDMD_PAIRED_KERNEL
// Two listed partners at once: pair_event's arithmetic, operation for operation, in the two
// lanes of an SSE2 register (baseline x86-64). IEEE operations round alike in either form
// (-ffp-contract=off: nothing fused), the selects keep pair_event's choices bit for bit
// (_mm_max_pd(y, x) is std::max(x, y), NaN and all), and the earlier partner is offered first,
// so the pair gives the events, and the trajectories, of two scalar calls. The square root and
// the division, the kernel's slowest operations, then serve two candidates each.
template <int M>
EDMD_INLINE void Engine::pair_event2(const Frame& f, const Particle& a, const Neighbour* nb, Best& best) const {
    constexpr bool kGravity = M & kModeGravity, kWall = M & kModeWall, kCurrent = M & kModeCurrent;
    static_assert((M & kModeLists) && !(M & kModeImages) && !(M & kModeSleep),
                  "pair_event2: one image, read from the list entry; no sleepers");
    const Particle& b0 = p_[nb[0].j];
    const Particle& b1 = p_[nb[1].j];
    auto both = [](double lo, double hi) { return _mm_set_pd(hi, lo); };  // lane 0: nb[0]
    auto pick = [](__m128d m, __m128d x, __m128d y) {                     // m ? x : y, by bits
        return _mm_or_pd(_mm_and_pd(m, x), _mm_andnot_pd(m, y));
    };
    const __m128d bx = both(b0.x, b1.x), by = both(b0.y, b1.y), bz = both(b0.z, b1.z);
    const __m128d bvx = both(b0.vx, b1.vx), bvy = both(b0.vy, b1.vy), bvz = both(b0.vz, b1.vz);
    const __m128d bt = both(b0.t, b1.t);
    const __m128d ax = _mm_set1_pd(a.x), ay = _mm_set1_pd(a.y), az = _mm_set1_pd(a.z);
    const __m128d avx = _mm_set1_pd(a.vx), avy = _mm_set1_pd(a.vy), avz = _mm_set1_pd(a.vz);
    const __m128d at = _mm_set1_pd(a.t);
    const __m128d g = _mm_set1_pd(f.g), hg = _mm_set1_pd(0.5 * f.g);  // 0.5 * f.g * d rounds as (0.5 g) d
    __m128d tr, dx, dy, dz, dvz;
    if constexpr (kCurrent) {
        tr = at;
        const __m128d d = _mm_sub_pd(at, bt);
        dx = _mm_sub_pd(_mm_add_pd(bx, _mm_mul_pd(bvx, d)), ax);
        dy = _mm_sub_pd(_mm_add_pd(by, _mm_mul_pd(bvy, d)), ay);
        if constexpr (kGravity) {
            dz = _mm_sub_pd(_mm_add_pd(bz, _mm_mul_pd(_mm_sub_pd(bvz, _mm_mul_pd(hg, d)), d)), az);
            dvz = _mm_sub_pd(_mm_sub_pd(bvz, _mm_mul_pd(g, d)), avz);
        } else {
            dz = _mm_sub_pd(_mm_add_pd(bz, _mm_mul_pd(bvz, d)), az);
            dvz = _mm_sub_pd(bvz, avz);
        }
    } else {
        const __m128d older = _mm_cmple_pd(bt, at);  // b is the earlier sphere E
        const __m128d ex = pick(older, bx, ax), lx = pick(older, ax, bx);
        const __m128d ey = pick(older, by, ay), ly = pick(older, ay, by);
        const __m128d ez = pick(older, bz, az), lz = pick(older, az, bz);
        const __m128d evx = pick(older, bvx, avx), evy = pick(older, bvy, avy), evz = pick(older, bvz, avz);
        const __m128d et = pick(older, bt, at), lt = pick(older, at, bt);
        const __m128d s = pick(older, _mm_set1_pd(1.0), _mm_set1_pd(-1.0));
        tr = lt;
        const __m128d d = _mm_sub_pd(lt, et);
        dx = _mm_mul_pd(s, _mm_sub_pd(_mm_add_pd(ex, _mm_mul_pd(evx, d)), lx));
        dy = _mm_mul_pd(s, _mm_sub_pd(_mm_add_pd(ey, _mm_mul_pd(evy, d)), ly));
        if constexpr (kGravity) {
            const __m128d lvz = pick(older, avz, bvz);
            dz = _mm_mul_pd(s, _mm_sub_pd(_mm_add_pd(ez, _mm_mul_pd(_mm_sub_pd(evz, _mm_mul_pd(hg, d)), d)), lz));
            dvz = _mm_mul_pd(s, _mm_sub_pd(_mm_sub_pd(evz, _mm_mul_pd(g, d)), lvz));
        } else {
            dz = _mm_mul_pd(s, _mm_sub_pd(_mm_add_pd(ez, _mm_mul_pd(evz, d)), lz));
            dvz = _mm_sub_pd(bvz, avz);
        }
    }
    const __m128d dvx = _mm_sub_pd(bvx, avx), dvy = _mm_sub_pd(bvy, avy);
    const __m128d v2 = _mm_add_pd(_mm_add_pd(_mm_mul_pd(dvx, dvx), _mm_mul_pd(dvy, dvy)), _mm_mul_pd(dvz, dvz));
    const __m128d mx = both(nb[0].mx, nb[1].mx), my = both(nb[0].my, nb[1].my);
    const __m128d ex = _mm_sub_pd(dx, _mm_mul_pd(_mm_set1_pd(f.lx), mx));
    const __m128d ey = _mm_sub_pd(dy, _mm_mul_pd(_mm_set1_pd(f.ly), my));
    __m128d ez = dz;
    if constexpr (!kWall) ez = _mm_sub_pd(dz, _mm_mul_pd(_mm_set1_pd(f.lz), both(nb[0].mz, nb[1].mz)));
    const __m128d bb = _mm_add_pd(_mm_add_pd(_mm_mul_pd(ex, dvx), _mm_mul_pd(ey, dvy)), _mm_mul_pd(ez, dvz));
    const __m128d c = _mm_sub_pd(_mm_add_pd(_mm_add_pd(_mm_mul_pd(ex, ex), _mm_mul_pd(ey, ey)), _mm_mul_pd(ez, ez)),
                                 _mm_set1_pd(1.0));
    const __m128d zero = _mm_setzero_pd();
    const __m128d disc = _mm_sub_pd(_mm_mul_pd(bb, bb), _mm_mul_pd(v2, c));
    const __m128d root = _mm_add_pd(tr, _mm_div_pd(c, _mm_sub_pd(_mm_sqrt_pd(_mm_max_pd(disc, zero)), bb)));
    const __m128d touching = _mm_cmple_pd(c, zero);
    const __m128d hit = _mm_and_pd(_mm_cmplt_pd(bb, zero), _mm_or_pd(touching, _mm_cmpge_pd(disc, zero)));
    const __m128d t = pick(hit, _mm_max_pd(_mm_set1_pd(f.time), pick(touching, tr, root)),
                           _mm_set1_pd(kInf));
    const double t0 = _mm_cvtsd_f64(t), t1 = _mm_cvtsd_f64(_mm_unpackhi_pd(t, t));
    bool better = t0 < best.t;
    best.t = better ? t0 : best.t;
    best.j = better ? nb[0].j : best.j;
    better = t1 < best.t;
    best.t = better ? t1 : best.t;
    best.j = better ? nb[1].j : best.j;
}
#endif

// A moving sphere against a sleeping (static) one: relative motion is a parabola, so contact
// is the first root of a quartic (static_contact, sleep.cpp). The image is the one the
// pair kernel would use: from the list entry, or the nearest one now.
template <int M>
EDMD_INLINE void Engine::static_pair(const Frame& f, int mover, int fixed, Best& best, int j,
                                     const Neighbour* nb, bool mover_is_i) const {
    constexpr bool kWall = M & kModeWall, kLists = M & kModeLists;
    const Particle& a = p_[mover];
    const Particle& b = p_[fixed];
    const double tau0 = f.time - a.t;
    const double dx = a.x - b.x, dy = a.y - b.y, dz = a.z - b.z;
    const double w[3] = {a.vx, a.vy, a.vz};
    double mx, my, mz;
    if constexpr (kLists) {  // the entry is j's image seen from i; d runs from fixed to mover
        const double s = mover_is_i ? -1.0 : 1.0;
        mx = s * nb->mx, my = s * nb->my, mz = s * nb->mz;
    } else {
        mx = round_nearest((dx + a.vx * tau0) * f.inv_lx);
        my = round_nearest((dy + a.vy * tau0) * f.inv_ly);
        mz = kWall ? 0.0 : round_nearest((dz + a.vz * tau0) * f.inv_lz);
    }
    auto image = [&](double ex, double ey, double ez) {
        const double d[3] = {ex, ey, ez};
        const double t = std::max(a.t + static_contact(d, w, 0.5 * f.g, tau0), f.time);
        if (t < best.t) best.t = t, best.j = j;
    };
    each_image<M>(f, dx, dy, dz, mx, my, mz, image);
}

inline void Engine::wall_event(int i, Event& best) const {
    const Particle& q = p_[i];
    double dz = q.z - 0.5;
    double tau;
    if (g_ != 0.0) {
        tau = descending_root(dz, q.vz, g_);
    } else {
        if (q.vz >= 0.0) return;
        tau = dz > 0.0 ? dz / -q.vz : 0.0;
    }
    double t = std::max(q.t + tau, time_);
    if (t < best.t) best = Event{t, -1, 0, kWall, 0};
}

inline void Engine::cell_event(int i, Event& best) const {
    // Unlike collisions, a crossing depends on which branch of its parabola the sphere is on
    // now, so it is predicted from the state at time_ (cells never feed back into trajectories).
    const Particle& q = p_[i];
    double dt = time_ - q.t;
    double x = q.x + q.vx * dt, y = q.y + q.vy * dt;
    double z = g_ != 0.0 ? q.z + (q.vz - 0.5 * g_ * dt) * dt : q.z + q.vz * dt;
    double vz = q.vz - g_ * dt;
    if (nl_ && g_ == 0.0) {  // straight flight: leaving the ball of radius skin/2 round the centre
        double dx = x - cx_[i], dy = y - cy_[i], dz = z - cz_[i];
        double v2 = q.vx * q.vx + q.vy * q.vy + q.vz * q.vz;
        if (v2 == 0.0) return;
        double b = dx * q.vx + dy * q.vy + dz * q.vz;
        double c = dx * dx + dy * dy + dz * dz - 0.25 * skin_ * skin_;
        if (c > 0.0) c = 0.0;  // a few ulps outside by rounding: leaving now
        double s = std::sqrt(b * b - v2 * c);
        double tau = b > 0.0 ? -c / (b + s) : (s - b) / v2;
        double t = time_ + std::max(0.0, tau);
        if (t < best.t) best = Event{t, -1, 0, kCell, 1};
        return;
    }
    if (nl_) {  // parabolic flight: leaving the cube of half-width skin/(2 sqrt 3) round the centre
        double tau = kInf;
        auto lin = [&](double x, double v, double c) {
            if (v > 0.0) tau = std::min(tau, (c + half_ - x) / v);
            else if (v < 0.0) tau = std::min(tau, (c - half_ - x) / v);
        };
        lin(x, q.vx, cx_[i]);
        lin(y, q.vy, cy_[i]);
        if (g_ != 0.0) {
            double hi = cz_[i] + half_, lo = cz_[i] - half_;
            double d = hi - z, disc = vz * vz - 2.0 * g_ * d;
            if (vz > 0.0 && disc >= 0.0) tau = std::min(tau, 2.0 * d / (vz + std::sqrt(disc)));
            else tau = std::min(tau, descending_root(z - lo, vz, g_));
        } else {
            lin(z, vz, cz_[i]);
        }
        if (tau < kInf) {
            double t = time_ + std::max(0.0, tau);
            if (t < best.t) best = Event{t, -1, 0, kCell, 1};
        }
        return;
    }
    // a face of the sphere's cell (with one cell along an axis: every box length, which only
    // re-predicts; see pair_event on images)
    // (by selects: which face comes first is as unpredictable as the pair kernel's outcomes)
    double bt = best.t;
    int ba = 0;
    auto linear = [&](double x, double v, int k, int image, double w, double l, int axis) {
        double lo = k * w + image * l;
        double bound = v > 0.0 ? lo + w : lo;
        double t = time_ + std::max(0.0, (bound - x) / v);
        t = v == 0.0 ? kInf : t;  // (and a 0 / 0 above is harmless)
        bool better = t < bt;
        bt = better ? t : bt;
        ba = better ? (v > 0.0 ? axis + 1 : -(axis + 1)) : ba;
    };
    linear(x, q.vx, kx_[i], img_[i].x, wx_, box_.lx, 0);
    linear(y, q.vy, ky_[i], img_[i].y, wy_, box_.ly, 1);
    if (!box_.wall) linear(z, vz, kz_[i], img_[i].z, wz_, box_.lz, 2);
    if (ba != 0) best = Event{bt, -1, 0, kCell, static_cast<std::int8_t>(ba)};
    if (!box_.wall) return;
    if (all_pairs_) return;
    double lo = kz_[i] * wz_, hi = lo + wz_;
    double tau = kInf;
    std::int8_t dir = 0;
    if (g_ != 0.0) {
        if (vz > 0.0) {  // ascending: through the top if the apex is above it
            double d = hi - z;
            double disc = vz * vz - 2.0 * g_ * d;
            if (disc >= 0.0) tau = 2.0 * d / (vz + std::sqrt(disc)), dir = 3;
        }
        // otherwise the descending branch: its root is the later one, so an apex just
        // below a boundary can never be mistaken for a crossing
        if (dir == 0 && kz_[i] > 0) tau = descending_root(z - lo, vz, g_), dir = -3;
    } else if (vz > 0.0) {
        tau = (hi - z) / vz, dir = 3;
    } else if (vz < 0.0 && kz_[i] > 0) {
        tau = (lo - z) / vz, dir = -3;
    }
    if (dir == 0) return;
    double t = time_ + std::max(0.0, tau);
    if (t < best.t) best = Event{t, -1, 0, kCell, dir};
}


// One candidate partner: the pair kernel, or with sleeping on, the static kernel when exactly
// one of the two sleeps (two sleepers never meet).
template <int M>
EDMD_INLINE void Engine::visit(const Frame& f, const Particle& a, int i, int j, bool ai, Best& b,
                               const Neighbour* nb) const {
    if constexpr ((M & kModeSleep) != 0) {
        if (ai) {
            if (!asleep_[j]) static_pair<M>(f, j, i, b, j, nb, false);
            return;
        }
        if (asleep_[j]) return static_pair<M>(f, i, j, b, j, nb, true);
    }
    pair_event<M>(f, a, j, b, nb);
}

// The kernels work on a local copy of the best event and of the box constants: through a
// reference the compiler would have to reload every member after each candidate.
template <int M>
inline void Engine::scan(int i, const Stencil& st, Event& best) const {
    const Frame f = frame();
    const Particle& a = p_[i];
    Best b{best.t, -1};
    const bool ai = (M & kModeSleep) && asleep_[i];
    for (int u = 0; u < st.nz; ++u)
        for (int v = 0; v < st.ny; ++v)
            for (int w = 0; w < st.nx; ++w)
                for (int j = cell_head_[cell_index(st.x[w], st.y[v], st.z[u])]; j >= 0; j = next_[j])
                    if (j != i) visit<M>(f, a, i, j, ai, b, nullptr);
    if (b.j >= 0) best = Event{b.t, b.j, count_[b.j], kPair, 0};
}

template <int M>
inline void Engine::predict_pairs(int i, Event& best) const {
    if (!all_pairs_ && !nl_) return scan<M>(i, stencil(i), best);
    const Frame f = frame();
    const Particle& a = p_[i];
    Best b{best.t, -1};
    const bool ai = (M & kModeSleep) && asleep_[i];
    if (all_pairs_) {
        for (std::size_t j = 0; j < n_; ++j)
            if (static_cast<int>(j) != i) visit<M>(f, a, i, static_cast<int>(j), ai, b, nullptr);
    } else {
        const Neighbour* nb = list_begin(i);
        const Neighbour* const end = nb + list_len_[i];
#if EDMD_PAIRED_KERNEL
        // (with a sleep rule, a sleeper takes the static kernel: the scalar loop decides per pair)
        if constexpr ((M & kModeLists) && !(M & kModeImages) && !(M & kModeSleep))
            if (paired_)
                for (; end - nb >= 2; nb += 2) pair_event2<M>(f, a, nb, b);
#endif
        for (; nb != end; ++nb) visit<M>(f, a, i, nb->j, ai, b, nb);
    }
    if (b.j >= 0) best = Event{b.t, b.j, count_[b.j], kPair, 0};
}


}  // namespace edmd
