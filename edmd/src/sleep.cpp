// Sleeping spheres: the static-contact root, the support test, sleep and wake.
// The rule and its evidence are in docs/settling.md; the why of each step is below.
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "engine.h"
#include "geometry.h"

namespace edmd {
using detail::kInf;

namespace {

// f(tau) = |r|^2 - 1 and its first two derivatives, r = d + w tau - h tau^2 z.
struct Quartic {
    const double* d;
    const double* w;
    double h;
    void at(double t, double& f, double& f1, double& f2) const {
        const double rx = d[0] + w[0] * t, ry = d[1] + w[1] * t, rz = d[2] + (w[2] - h * t) * t;
        const double vz = w[2] - 2.0 * h * t;
        f = rx * rx + ry * ry + rz * rz - 1.0;
        f1 = 2.0 * (rx * w[0] + ry * w[1] + rz * vz);
        f2 = 2.0 * (w[0] * w[0] + w[1] * w[1] + vz * vz - 2.0 * h * rz);
    }
    double f(double t) const { double a, b, c; at(t, a, b, c); return a; }
    double f1(double t) const { double a, b, c; at(t, a, b, c); return b; }
};

// A root of g in [a, b] where g(a) and g(b) differ in sign: Newton steps kept inside the
// bracket, bisection where Newton would leave it or stall. Returns the end of the final
// bracket on a's side (so for f, a point still outside contact).
template <class G>
double bracketed_root(G g, double a, double b, double ga) {
    const bool a_positive = ga > 0.0;
    double x = 0.5 * (a + b);
    for (int it = 0; it < 200; ++it) {
        double v, dv;
        g(x, v, dv);
        if (v == 0.0) return x;
        if ((v > 0.0) == a_positive) a = x; else b = x;
        const double width = b - a;
        if (!(width > 4e-16 * std::max(1.0, std::fabs(b)))) break;
        double next = dv != 0.0 ? x - v / dv : a + 0.5 * width;
        if (!(next > a && next < b) || it % 8 == 7) next = a + 0.5 * width;  // keep halving now and then
        x = next;
    }
    return a;
}
}  // namespace

double static_contact(const double d[3], const double w[3], double h, double tau0) {
    if (!(h > 0.0)) throw std::invalid_argument("static_contact needs gravity (h > 0)");
    const Quartic q{d, w, h};
    // Horizontal flight is a straight line: contact needs it within one diameter, which
    // bounds the search to one window (and rejects most neighbours at once).
    double lo = tau0, hi = kInf;
    const double a = w[0] * w[0] + w[1] * w[1], b = d[0] * w[0] + d[1] * w[1];
    const double c = d[0] * d[0] + d[1] * d[1] - 1.0;
    if (a == 0.0) {
        if (c > 0.0) return kInf;
    } else {
        const double disc = b * b - a * c;
        if (disc < 0.0) return kInf;
        const double s = std::sqrt(disc);
        const double t1 = b > 0.0 ? c / (-b - s) : (-b + s) / a;   // cancellation-free roots
        const double t0 = b > 0.0 ? (-b - s) / a : c / (-b + s);
        const double ta = std::min(t0, t1), tb = std::max(t0, t1);
        if (tb < tau0) return kInf;
        lo = std::max(lo, ta);
        hi = tb;
    }
    // Beyond the Cauchy bound of f and f' the quartic (leading term h^2 tau^4) only grows.
    const double c3 = 2.0 * h * std::fabs(w[2]), c2 = std::fabs(w[0] * w[0] + w[1] * w[1] + w[2] * w[2] - 2.0 * h * d[2]);
    const double c1 = 2.0 * std::fabs(d[0] * w[0] + d[1] * w[1] + d[2] * w[2]);
    const double c0 = std::fabs(d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - 1.0);
    const double bound = 1.0 + 3.0 * std::max(std::max(c3, c2), std::max(c1, c0)) / (h * h);
    hi = std::min(hi, std::max(bound, tau0));
    if (!(lo < hi)) {
        if (lo == tau0) {  // a window of one instant: contact now only if overlapping and approaching
            double f, f1, f2;
            q.at(lo, f, f1, f2);
            return f <= 0.0 && f1 < 0.0 ? lo : kInf;
        }
        return kInf;
    }
    // contact now: overlapping (by rounding) and moving inwards
    double f0, f10, f20;
    q.at(lo, f0, f10, f20);
    if (lo == tau0 && f0 <= 0.0 && (f10 < 0.0 || (f10 == 0.0 && f20 < 0.0))) return lo;
    // f' is monotone between the roots of f'' (a quadratic), f between the roots of f'.
    double cuts[8];
    int nc = 0;
    cuts[nc++] = lo;
    {
        const double disc = w[2] * w[2] - (2.0 / 3.0) * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2] - 2.0 * h * d[2]);
        if (disc > 0.0) {
            const double s = std::sqrt(disc);
            for (double r : {(w[2] - s) / (2.0 * h), (w[2] + s) / (2.0 * h)})
                if (r > lo && r < hi) cuts[nc++] = r;
        }
    }
    cuts[nc++] = hi;
    double crit[8];
    int nk = 0;
    crit[nk++] = lo;
    auto g1 = [&](double t, double& v, double& dv) { double f; q.at(t, f, v, dv); };
    for (int k = 0; k + 1 < nc; ++k) {
        const double fa = q.f1(cuts[k]), fb = q.f1(cuts[k + 1]);
        if ((fa < 0.0 && fb > 0.0) || (fa > 0.0 && fb < 0.0)) {
            const double r = bracketed_root(g1, cuts[k], cuts[k + 1], fa);
            if (r > crit[nk - 1] && r < hi) crit[nk++] = r;
        }
    }
    crit[nk++] = hi;
    auto g0 = [&](double t, double& v, double& dv) { double f2; q.at(t, v, dv, f2); };
    double fa = f0;
    for (int k = 0; k + 1 < nk; ++k) {
        const double fb = q.f(crit[k + 1]);
        if (fa > 0.0 && fb <= 0.0) return bracketed_root(g0, crit[k], crit[k + 1], fa);
        fa = fb;
    }
    return kInf;
}

void Engine::set_sleep(SleepRule rule) {
    if (rule.on()) {
        if (!box_.wall || !(g_ > 0.0)) throw std::invalid_argument("sleeping needs a bed: a wall and gravity > 0");
        if (!(rule.gap >= 0.0) || !(rule.hop >= 0.0) || !(rule.wake >= 0.0) || !(rule.hop < rule.speed))
            throw std::invalid_argument("sleep rule needs gap >= 0, wake >= 0 and 0 <= hop < speed");
        if (nl_ && rule.gap > 0.5 * skin_)
            throw std::invalid_argument("sleep gap must be at most half the neighbour-list skin");
    }
    sleep_ = rule;
    if (!sleep_.on()) {  // every sphere awake, as in the plain engine
        std::fill(asleep_.begin(), asleep_.end(), 0);
        n_awake_ = n_;
    }
    setup_grid();
}

void Engine::copy_asleep(std::uint8_t* out) const {
    for (std::size_t e = 0; e < n_; ++e) out[e] = asleep_[int_[e]];
}

void Engine::set_asleep(const std::uint8_t* in) {
    if (!sleep_.on()) throw std::invalid_argument("sleeping spheres need a sleep rule");
    n_awake_ = 0;
    for (std::size_t e = 0; e < n_; ++e) {
        const int i = int_[e];
        asleep_[i] = in[e] ? 1 : 0;
        if (asleep_[i]) p_[i].vx = p_[i].vy = p_[i].vz = 0.0;
        else ++n_awake_;
    }
}

// r_i - r_j at time_, nearest image (sleepers are where they fell asleep).
void Engine::offset_now(int i, int j, double d[3]) const {
    auto at = [&](int k, double r[3]) {
        const Particle& q = p_[k];
        const double dt = asleep_[k] ? 0.0 : time_ - q.t;
        r[0] = q.x + q.vx * dt;
        r[1] = q.y + q.vy * dt;
        r[2] = q.z + (q.vz - 0.5 * g_ * dt) * dt;
    };
    double a[3], b[3];
    at(i, a);
    at(j, b);
    d[0] = a[0] - b[0];
    d[1] = a[1] - b[1];
    d[2] = a[2] - b[2];
    d[0] -= box_.lx * std::nearbyint(d[0] * inv_lx_);
    d[1] -= box_.ly * std::nearbyint(d[1] * inv_ly_);
}

// Every sphere that can be within 1 + gap of i now. With lists a sleeper sits on its list
// centre (relist at sleep) and a moving sphere within skin/2 of its own, so gap <= skin/2
// keeps them listed; without lists the cells are gap wider (setup_grid).
template <class F>
void Engine::for_neighbours(int i, F f) {
    if (all_pairs_) {
        for (std::size_t j = 0; j < n_; ++j)
            if (static_cast<int>(j) != i) f(static_cast<int>(j));
    } else if (nl_) {
        const Neighbour* list = list_begin(i);
        for (int k = 0, len = list_len_[i]; k < len; ++k) f(list[k].j);
    } else {
        const Stencil st = stencil(i);
        for (int u = 0; u < st.nz; ++u)
            for (int v = 0; v < st.ny; ++v)
                for (int w = 0; w < st.nx; ++w)
                    for (int j = cell_head_[cell_index(st.x[w], st.y[v], st.z[u])]; j >= 0; j = next_[j])
                        if (j != i) f(j);
    }
}

// Whether the contacts of i (within gap) with static or slow spheres can hold it against
// gravity: the wall, or three contact normals (from support to sphere) whose cone contains
// +z, the condition for non-negative normal forces to balance its weight (frictionless
// spheres). Slow moving neighbours count: a frictionless bed jams collectively, spheres of
// one layer holding each other sideways, and requiring sleeping supports only leaves such a
// layer rattling for ever (measured: docs/settling.md).
bool Engine::supported(int i) {
    const Particle& q = p_[i];
    if (q.z - 0.5 <= sleep_.gap) return true;
    double nrm[24][3];
    int k = 0;
    const double reach2 = (1.0 + sleep_.gap) * (1.0 + sleep_.gap);
    const double slow2 = sleep_.speed * sleep_.speed;
    for_neighbours(i, [&](int j) {
        if (k == 24) return;
        if (!asleep_[j]) {  // a slow moving neighbour may hold i too (frictionless beds jam collectively)
            const Particle& o = p_[j];
            const double vz = o.vz - g_ * (time_ - o.t);
            if (!(o.vx * o.vx + o.vy * o.vy + vz * vz < slow2)) return;
        }
        double d[3];
        offset_now(i, j, d);
        const double r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        if (r2 > reach2) return;
        const double r = std::sqrt(r2);
        nrm[k][0] = d[0] / r, nrm[k][1] = d[1] / r, nrm[k][2] = d[2] / r;
        ++k;
    });
    auto cross_z = [](const double* a, const double* b) { return a[0] * b[1] - a[1] * b[0]; };  // z . (a x b)
    for (int a = 0; a < k; ++a)
        for (int b = a + 1; b < k; ++b) {
            const double zab = cross_z(nrm[a], nrm[b]);
            for (int c = b + 1; c < k; ++c) {
                const double* na = nrm[a];
                const double* nb = nrm[b];
                const double* nc = nrm[c];
                const double bc[3] = {nb[1] * nc[2] - nb[2] * nc[1], nb[2] * nc[0] - nb[0] * nc[2], nb[0] * nc[1] - nb[1] * nc[0]};
                const double det = na[0] * bc[0] + na[1] * bc[1] + na[2] * bc[2];
                if (std::fabs(det) < 1e-9) continue;
                // Cramer: lambda = (z.(b x c), z.(c x a), z.(a x b)) / det, all >= 0
                const double la = bc[2] / det, lb = cross_z(nc, na) / det, lc = zab / det;
                if (la >= 0.0 && lb >= 0.0 && lc >= 0.0) return true;
            }
        }
    return false;
}

// Called just after i touched a static support: asleep if slow and held.
void Engine::maybe_sleep(int i) {
    Particle& q = p_[i];
    const double v2 = q.vx * q.vx + q.vy * q.vy + q.vz * q.vz;
    // Below the sleep speed and held: asleep at once. Below the wake speed and held without a
    // break for kHoldTime: a rattler in its cage (e -> 1 keeps it rattling for ever), asleep.
    if (!(v2 < sleep_.wake * sleep_.wake) || !supported(i)) {
        held_since_[i] = kInf;
        return;
    }
    if (v2 < sleep_.speed * sleep_.speed) return fall_asleep(i);
    if (held_since_[i] == kInf) held_since_[i] = time_;
    else if (time_ - held_since_[i] >= kHoldTime) fall_asleep(i);
}

void Engine::fall_asleep(int i) {
    Particle& q = p_[i];
    rebase(i, time_);
    q.vx = q.vy = q.vz = 0.0;
    held_since_[i] = kInf;
    asleep_[i] = 1;
    ++count_[i];
    --n_awake_;
    ++counts_.sleep;
    if (nl_) relist(i);
}

void Engine::wake(int i) {
    asleep_[i] = 0;
    p_[i].t = time_;  // at rest where it slept; gravity acts from now on
    ++count_[i];
    ++n_awake_;
    ++counts_.wake;
}

// A woken sphere no longer holds what rests on it: wake every sleeper above it within the
// contact gap, and theirs in turn, so nothing is left floating.
void Engine::wake_cascade(int start, std::vector<int>& woken) {
    std::vector<int> stack{start};
    const double reach2 = (1.0 + sleep_.gap) * (1.0 + sleep_.gap);
    while (!stack.empty()) {
        const int k = stack.back();
        stack.pop_back();
        for_neighbours(k, [&](int j) {
            if (!asleep_[j]) return;
            double d[3];
            offset_now(j, k, d);
            if (d[2] <= 0.0 || d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > reach2) return;
            wake(j);
            woken.push_back(j);
            stack.push_back(j);
        });
    }
}

void Engine::do_static_pair(int m, int s, double t) {
    rebase(m, t);
    rebase(s, t);
    double d[3];
    offset_now(m, s, d);
    const double r = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    const double nx = d[0] / r, ny = d[1] / r, nz = d[2] / r;
    Particle& a = p_[m];
    const double vn = a.vx * nx + a.vy * ny + a.vz * nz;  // < 0: approaching the sleeper
    if (-vn > sleep_.wake) {  // a hard hit: the sleeper takes part as a sphere again
        wake(s);
        woken_.clear();
        wake_cascade(s, woken_);
        collide(m, s, t);
        predict(m);
        predict(s);
        for (int k : woken_) predict(k);
        return;
    }
    // A gentle hit: the sleeper is a fixed obstacle (infinite mass). Off a support below, the
    // sphere leaves upwards at no less than hop: that separates it from every support below
    // at once (a normal floor would not: between two supports it ping-pongs at zero time).
    if (vn < 0.0) {
        const bool recent = law_.law == Law::TC && t - last_collision_[m] < law_.t_c;
        const double s = -(1.0 + law_.coefficient(-vn, recent)) * vn;
        a.vx += s * nx, a.vy += s * ny, a.vz += s * nz;
    }
    if (nz > 0.0 && a.vz < sleep_.hop) a.vz = sleep_.hop;
    max_overlap_ = std::max(max_overlap_, 1.0 - r);
    const bool jammed = chatter(m, t);
    last_collision_[m] = t;
    ++count_[m];
    ++counts_.pair;
    if (log_.size() < log_max_) log_.push_back({clock0_ + t, ext_[m], ext_[s], kPair});
    note(m, s);
    if (jammed) fall_asleep(m); else maybe_sleep(m);
    predict(m);
}

// Static contacts that recur at the same instant mean a sphere wedged between static ones
// with no free flight left (a resting contact in several directions at once): after
// kJamEvents of them in a row it is held, whatever its speed, and sleeps.
bool Engine::chatter(int i, double t) {
    chatter_[i] = t == last_collision_[i] ? chatter_[i] + 1 : 0;
    return chatter_[i] >= kJamEvents;
}

}  // namespace edmd
