#include "engine.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <sstream>
#include <utility>

#include "kernels.h"

namespace edmd {

namespace {
constexpr std::size_t kRecent = 4096;  // event slots kept for error messages
}  // namespace

Engine::Engine(std::size_t n, const double* pos, const double* vel, Box box, double gravity,
               Restitution law, double time, const double* last_collision, bool all_pairs,
               double skin)
    : n_(n), p_(n), last_collision_(n, -kInf), box_(box), g_(gravity), law_(law), time_(time),
      all_pairs_(all_pairs), asleep_(n, 0), n_awake_(n), recent_(kRecent, -1) {
    law_.prepare();  // the table's slopes, and every law's parameters checked once more
    nl_ = skin > 0.0 && !all_pairs;
    skin_ = nl_ ? skin : 0.0;
    // a ball of radius skin/2 bounds straight flights; under gravity the exit from a ball is a
    // quartic, so a cube inscribed in that ball (half-width skin / (2 sqrt 3)) is used instead
    half_ = skin_ / (2.0 * std::sqrt(3.0));
    reach2_ = (1.0 + skin_) * (1.0 + skin_);
    for (std::size_t i = 0; i < n; ++i) {
        p_[i] = {pos[3 * i], pos[3 * i + 1], pos[3 * i + 2],
                 vel[3 * i], vel[3 * i + 1], vel[3 * i + 2], time};
        if (last_collision) last_collision_[i] = last_collision[i];
    }
    next_.assign(n, -1); prev_.assign(n, -1); cell_of_.assign(n, -1);
    kx_.assign(n, 0); ky_.assign(n, 0); kz_.assign(n, 0);
    img_.assign(n, Frames{0, 0, 0});
    count_.assign(n, 0);
    ext_.resize(n); int_.resize(n);
    for (std::size_t k = 0; k < n; ++k) ext_[k] = int_[k] = static_cast<int>(k);
    ev_.assign(n, Event{kInf, -1, 0, kNone, 0});
    cross_.assign(n, Event{kInf, -1, 0, kNone, 0});
    inv_lx_ = 1.0 / box_.lx; inv_ly_ = 1.0 / box_.ly; inv_lz_ = box_.wall ? 0.0 : 1.0 / box_.lz;
    virial_t0_ = time;
    setup_grid();
    for (auto& q : p_) {  // the stored state is always wrapped into the box
        q.x = wrap(q.x, box_.lx);
        q.y = wrap(q.y, box_.ly);
        if (!box_.wall) q.z = wrap(q.z, box_.lz);
    }
}

void Engine::rebase(int i, double t) {
    Particle& q = p_[i];
    if (sleep_.on() && asleep_[i]) { q.t = t; return; }  // static: no flight, no gravity
    double dt = t - q.t;
    q.x += q.vx * dt;
    q.y += q.vy * dt;
    if (g_ != 0.0) {
        q.z += (q.vz - 0.5 * g_ * dt) * dt;
        q.vz -= g_ * dt;
    } else {
        q.z += q.vz * dt;
    }
    q.t = t;
}

void Engine::sync_all(double t) {
    for (std::size_t i = 0; i < n_; ++i) {
        rebase(static_cast<int>(i), t);
        Particle& q = p_[i];
        q.x = wrap(q.x, box_.lx);
        q.y = wrap(q.y, box_.ly);
        if (!box_.wall) q.z = wrap(q.z, box_.lz);
    }
    time_ = t;
}

namespace {
template <class Fn, std::size_t... K, class Make>
constexpr std::array<Fn, sizeof...(K)> kernel_table(std::index_sequence<K...>, Make make) {
    return {make(std::integral_constant<int, static_cast<int>(K)>{})...};
}
}  // namespace

bool Engine::paired_available() { return EDMD_PAIRED_KERNEL != 0; }

int Engine::kernel_mode(int i) const {
    return mode_ | (p_[i].t == time_ ? kModeCurrent : 0);
}

void Engine::schedule(int i) {
    calendar_.set(i, std::min(ev_[i].t, cross_[i].t));
}

void Engine::predict(int i) {
    Event best{kInf, -1, 0, kNone, 0};
    Event c{kInf, -1, 0, kNone, 0};
    if (!(sleep_.on() && asleep_[i])) {  // a sleeper meets moving spheres only
        if (box_.wall) wall_event(i, best);
        cell_event(i, c);
    }
    cross_[i] = c;
    // one kernel per geometry and clock state, so the kernel's tests fold away at compile time
    using Fn = void (Engine::*)(int, Event&) const;
    static constexpr auto table = kernel_table<Fn>(std::make_index_sequence<kModeCount>{},
                                                   [](auto m) -> Fn { return &Engine::predict_pairs<decltype(m)::value>; });
    (this->*table[kernel_mode(i)])(i, best);
    ev_[i] = best;
    schedule(i);
}

// ---- event processing ----

void Engine::note(std::int32_t i, std::int32_t j) {
    recent_[recent_pos_++ % kRecent] = i;
    if (j >= 0) recent_[recent_pos_++ % kRecent] = j;
}

void Engine::do_pair(int i, int j, double t) {
    if (sleep_.on() && (asleep_[i] | asleep_[j])) return do_static_pair(asleep_[i] ? j : i, asleep_[i] ? i : j, t);
    collide(i, j, t);
    predict(i);
    predict(j);
}

void Engine::collide(int i, int j, double t) {
    rebase(i, t);
    rebase(j, t);
    Particle& a = p_[i];
    Particle& b = p_[j];
    double dx = a.x - b.x, dy = a.y - b.y, dz = a.z - b.z;
    dx -= box_.lx * round_nearest(dx * inv_lx_);
    dy -= box_.ly * round_nearest(dy * inv_ly_);
    if (!box_.wall) dz -= box_.lz * round_nearest(dz * inv_lz_);
    double r = std::sqrt(dx * dx + dy * dy + dz * dz);
    double nx = dx / r, ny = dy / r, nz = dz / r;
    double vn = (a.vx - b.vx) * nx + (a.vy - b.vy) * ny + (a.vz - b.vz) * nz;
    if (vn < 0.0) {
        bool recent = law_.uses_recent() &&
                      (t - last_collision_[i] < law_.t_c || t - last_collision_[j] < law_.t_c);
        double e = law_.coefficient(-vn, recent);
        double s = -0.5 * (1.0 + e) * vn;  // impulse magnitude on i along n
        a.vx += s * nx; a.vy += s * ny; a.vz += s * nz;
        b.vx -= s * nx; b.vy -= s * ny; b.vz -= s * nz;
        virial_ += s * r;
    }
    max_overlap_ = std::max(max_overlap_, 1.0 - r);
    last_collision_[i] = last_collision_[j] = t;
    ++count_[i];
    ++count_[j];
    ++counts_.pair;
    if (log_.size() < log_max_) log_.push_back({clock0_ + t, ext_[i], ext_[j], kPair});
    note(i, j);
}

void Engine::do_wall(int i, double t) {
    rebase(i, t);
    Particle& q = p_[i];
    max_overlap_ = std::max(max_overlap_, 0.5 - q.z);
    if (q.z < 0.5) q.z = 0.5;  // a rounding-level overlap, removed so the next root is clean
    if (q.vz < 0.0) {
        bool recent = law_.uses_recent() && t - last_collision_[i] < law_.t_c;
        q.vz = -law_.coefficient(-q.vz, recent) * q.vz;
    }
    if (sleep_.on() && q.vz < sleep_.hop) q.vz = sleep_.hop;  // never a resting contact
    const bool jammed = sleep_.on() && chatter(i, t);
    last_collision_[i] = t;
    ++count_[i];
    ++counts_.wall;
    if (log_.size() < log_max_) log_.push_back({clock0_ + t, ext_[i], -1, kWall});
    note(i, -1);
    if (jammed) fall_asleep(i);
    else if (sleep_.on()) maybe_sleep(i);
    predict(i);
}

void Engine::do_exit(int i) {
    relist(i);
    ++counts_.cell;
    predict(i);
}

void Engine::do_cell(int i, int dir) {
    if (nl_) return do_exit(i);
    cell_remove(i);
    int axis = std::abs(dir) - 1;
    int step = dir > 0 ? 1 : -1;
    if (axis == 0) {
        kx_[i] += step;
        if (kx_[i] == ncx_) kx_[i] = 0, ++img_[i].x;
        else if (kx_[i] < 0) kx_[i] = ncx_ - 1, --img_[i].x;
    } else if (axis == 1) {
        ky_[i] += step;
        if (ky_[i] == ncy_) ky_[i] = 0, ++img_[i].y;
        else if (ky_[i] < 0) ky_[i] = ncy_ - 1, --img_[i].y;
    } else if (box_.wall) {
        kz_[i] += step;
        if (kz_[i] >= ncz_) grow_z(kz_[i] + 2);
    } else {
        kz_[i] += step;
        if (kz_[i] == ncz_) kz_[i] = 0, ++img_[i].z;
        else if (kz_[i] < 0) kz_[i] = ncz_ - 1, --img_[i].z;
    }
    cell_insert(i);
    ++counts_.cell;
    // The stored collision stays a lower bound for every old neighbour (a stale one is
    // caught when it comes due), so only the face of cells that just came into reach is new.
    Event c{kInf, -1, 0, kNone, 0};
    cell_event(i, c);
    cross_[i] = c;
    Stencil st = stencil(i);
    bool any = true;
    auto face = [step](int* ks, int& n) {  // the stencil's end in the direction of travel
        ks[0] = ks[step > 0 ? n - 1 : 0], n = 1;
    };
    if (axis == 0) face(st.x, st.nx);
    else if (axis == 1) face(st.y, st.ny);
    else if (box_.wall) {
        int kz = kz_[i] + step;
        any = kz >= 0 && kz < ncz_;
        st.z[0] = kz, st.nz = 1;
    } else {
        face(st.z, st.nz);
    }
    Event best = ev_[i];
    if (any) {
        using Fn = void (Engine::*)(int, const Stencil&, Event&) const;
        static constexpr auto table = kernel_table<Fn>(std::make_index_sequence<kModeCount>{},
                                                       [](auto m) -> Fn { return &Engine::scan<decltype(m)::value>; });
        (this->*table[kernel_mode(i)])(i, st, best);
    }
    ev_[i] = best;
    schedule(i);
}

bool Engine::step(double t_end, bool& was_pair) {
    was_pair = false;
    int i = calendar_.top();
    if (cross_[i].t <= ev_[i].t) {
        if (!(cross_[i].t <= t_end)) return false;
        time_ = cross_[i].t;
        do_cell(i, cross_[i].axis);
        return true;
    }
    const Event e = ev_[i];
    if (!(e.t <= t_end)) return false;
    time_ = e.t;
    switch (e.kind) {
        case kPair:
            if (count_[e.partner] != e.partner_count) {
                ++counts_.stale;
                predict(i);
            } else {
                do_pair(i, e.partner, e.t);
                was_pair = true;
            }
            break;
        case kWall: do_wall(i, e.t); break;
        default: return false;  // nothing can ever happen (a lone sphere at rest)
    }
    return true;
}

void Engine::collapse(std::uint64_t events, double t_target, bool frozen) const {
    std::map<int, int> freq;
    for (auto k : recent_) if (k >= 0) ++freq[ext_[k]];
    std::vector<std::pair<int, int>> top(freq.begin(), freq.end());
    std::sort(top.begin(), top.end(), [](auto& a, auto& b) { return a.second > b.second || (a.second == b.second && a.first < b.first); });
    std::ostringstream s;
    if (frozen)
        s << "zero-time event loop: restitution law " << law_.describe() << ", " << events
          << " events, time stuck at t=" << clock0_ + time_ << " (target t=" << clock0_ + t_target
          << "): a sphere at rest on the wall or inelastic collapse. Spheres most involved in the last ";
    else
        s << "event cap exceeded: restitution law " << law_.describe() << " needed more than " << events
          << " events (reached t=" << clock0_ + time_ << " of target t=" << clock0_ + t_target
          << "): inelastic collapse or a law that chatters. Spheres most involved in the last ";
    s << std::min<std::size_t>(kRecent, recent_pos_) << " event slots:";
    for (std::size_t k = 0; k < top.size() && k < 8; ++k) s << " " << top[k].first << " (" << top[k].second << ")";
    throw CollapseError(s.str());
}

std::uint64_t Engine::advance(double dt, std::uint64_t cap, bool until_asleep) {
    if (n_ == 0) { time_ += dt; return 0; }
    until_asleep = until_asleep && sleep_.on();
    if (until_asleep && n_awake_ == 0) return 0;
    rebuild();
    double t_end = time_ + dt;
    Guard g{0, 0, time_};
    bool was_pair;
    while (step(t_end, was_pair)) {
        guard(g, cap, t_end);
        if (until_asleep && n_awake_ == 0) { t_end = time_; break; }  // static: nothing more happens
    }
    sync_all(t_end);
    return g.events;
}

void Engine::guard(Guard& g, std::uint64_t cap, double t_target) const {
    if (++g.events > cap) collapse(g.events - 1, t_target, false);
    // time standing still for this long is a zero-time loop (a sphere resting on the wall)
    g.frozen = time_ == g.last ? g.frozen + 1 : 0;
    g.last = time_;
    if (g.frozen > 64 * n_ + 1024) collapse(g.events, t_target, true);
}

std::uint64_t Engine::advance_observed(double dt, std::size_t k, std::uint64_t cap, double* lowest, double* samples) {
    if (n_ == 0) {  // what the observables read of an empty box, at every sample
        for (std::size_t s = 0; s < k; ++s) samples[3 * s] = -kInf, samples[3 * s + 1] = samples[3 * s + 2] = 0.0;
        time_ += dt * static_cast<double>(k);
        return 0;
    }
    rebuild();  // restarts the clocks: the times below are taken after it, as advance() takes its end
    const double t0 = time_, t_end = time_ + dt * static_cast<double>(k);
    Guard g{0, 0, time_};
    bool was_pair;
    for (std::size_t s = 1; s <= k; ++s) {
        const double t_s = s == k ? t_end : t0 + dt * static_cast<double>(s);
        while (step(t_s, was_pair)) guard(g, cap, t_end);
        observe(t_s, lowest, samples + 3 * (s - 1));
    }
    sync_all(t_end);
    return g.events;
}

// Each sphere's free flight from its own clock to t, as rebase() would move it, without moving it.
void Engine::observe(double t, double* lowest, double* sample) const {
    double top = -kInf, sum_z = 0.0, k = 0.0;
    for (std::size_t e = 0; e < n_; ++e) {
        const Particle& q = p_[int_[e]];
        double z = q.z, vz = q.vz;
        if (!(sleep_.on() && asleep_[int_[e]])) {
            const double d = t - q.t;
            if (g_ != 0.0) {
                z += (q.vz - 0.5 * g_ * d) * d;
                vz -= g_ * d;
            } else {
                z += q.vz * d;
            }
        }
        if (!box_.wall) z = wrap(z, box_.lz);  // as sync_all() stores it
        lowest[e] = std::min(lowest[e], z);
        top = std::max(top, z);
        sum_z += z;
        k += q.vx * q.vx + q.vy * q.vy + vz * vz;
    }
    sample[0] = top;
    sample[1] = sum_z / static_cast<double>(n_);
    sample[2] = 0.5 * k;
}

std::uint64_t Engine::advance_collisions(std::uint64_t n_pair, std::uint64_t cap) {
    if (n_ == 0 || n_pair == 0) return 0;
    rebuild();
    std::uint64_t events = 0, pairs = 0, frozen = 0;
    bool was_pair;
    double last = time_;
    while (pairs < n_pair && step(kInf, was_pair)) {
        if (++events > cap) collapse(events - 1, kInf, false);
        pairs += was_pair;
        frozen = time_ == last ? frozen + 1 : 0;
        last = time_;
        if (frozen > 64 * n_ + 1024) collapse(events, kInf, true);
    }
    sync_all(time_);
    return events;
}

std::size_t Engine::tap(double amplitude, double layer_height) {
    if (sleep_.on()) {
        for (std::size_t i = 0; i < n_; ++i)
            if (asleep_[i]) { asleep_[i] = 0; ++count_[i]; ++counts_.wake; }
        n_awake_ = n_;
    }
    std::size_t tapped = 0;
    for (std::size_t i = 0; i < n_; ++i) {
        if (p_[i].z < layer_height) {
            p_[i].vz += amplitude;
            ++count_[i];
            ++tapped;
        }
    }
    return tapped;
}

// ---- observables (the state is synchronised between calls) ----

// Observables read the spheres in the caller's order, so sums round as theirs would.
void Engine::copy_positions(double* out) const {
    for (std::size_t e = 0; e < n_; ++e) {
        const Particle& q = p_[int_[e]];
        out[3 * e] = q.x, out[3 * e + 1] = q.y, out[3 * e + 2] = q.z;
    }
}
void Engine::copy_velocities(double* out) const {
    for (std::size_t e = 0; e < n_; ++e) {
        const Particle& q = p_[int_[e]];
        out[3 * e] = q.vx, out[3 * e + 1] = q.vy, out[3 * e + 2] = q.vz;
    }
}
void Engine::copy_last_collision(double* out) const {
    for (std::size_t e = 0; e < n_; ++e) out[e] = clock0_ + last_collision_[int_[e]];
}
double Engine::kinetic_energy() const {
    double k = 0.0;
    for (std::size_t e = 0; e < n_; ++e) {
        const Particle& q = p_[int_[e]];
        k += q.vx * q.vx + q.vy * q.vy + q.vz * q.vz;
    }
    return 0.5 * k;
}
double Engine::potential_energy() const {
    double u = 0.0;
    for (std::size_t e = 0; e < n_; ++e) u += p_[int_[e]].z;
    return g_ * u;
}
double Engine::max_z() const {
    double m = -kInf;
    for (const auto& q : p_) m = std::max(m, q.z);
    return m;
}
double Engine::mean_z() const {
    double s = 0.0;
    for (std::size_t e = 0; e < n_; ++e) s += p_[int_[e]].z;
    return n_ ? s / static_cast<double>(n_) : 0.0;
}

// ---- calendar ----

void Engine::calendar_reset() {
    calendar_.begin(n_);
    for (std::size_t u = 0; u < n_; ++u) ev_[u] = cross_[u] = Event{kInf, -1, 0, kNone, 0};
}

}  // namespace edmd
