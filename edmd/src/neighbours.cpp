// Neighbour structures: the cell grid (spheres, or list centres, in linked cells) and the
// neighbour lists (one pool, list centres, symmetric lists); rebuilt from the state at the
// start of every advance (engine.h: caches, never the source of truth).
#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <vector>

#include "engine.h"
#include "geometry.h"

namespace edmd {
using namespace detail;

void Engine::setup_grid() {
    // Sleeping looks for static contacts within 1 + gap of a sphere: without lists the cells
    // (which hold the spheres themselves) are widened by gap so the stencil holds them all.
    const double sleep_gap = sleep_.on() ? sleep_.gap : 0.0;
    double wmin = kCellMin * (1.0 + skin_ + (nl_ ? 0.0 : sleep_gap));
    auto ncells = [wmin](double l) {
        int c = static_cast<int>(std::floor(l / wmin));
        return c < 3 ? 1 : c;  // fewer than 3 cells would alias the 27-cell stencil
    };
    if (nl_ && (ncells(box_.lx) < 3 || ncells(box_.ly) < 3 || (!box_.wall && ncells(box_.lz) < 3))) {
        nl_ = false;  // a box this small gains nothing from lists: use the cell stencil
        skin_ = half_ = 0.0;
        reach2_ = 1.0;
        wmin = kCellMin * (1.0 + sleep_gap);
    }
    if (nl_) {
        cx_.assign(n_, 0.0); cy_.assign(n_, 0.0); cz_.assign(n_, 0.0);
        wc_.assign(n_, Centre{0.0, 0.0, 0.0});
        list_cap_ = 16;
        list_pool_.assign(n_ * list_cap_, Neighbour{});
        list_len_.assign(n_, 0);
        mark_.assign(n_, 0);
    }
    ncx_ = all_pairs_ ? 1 : ncells(box_.lx);
    ncy_ = all_pairs_ ? 1 : ncells(box_.ly);
    wx_ = box_.lx / ncx_;
    wy_ = box_.ly / ncy_;
    if (box_.wall) {
        wz_ = wmin;
        double top = 0.0;
        for (const auto& q : p_) top = std::max(top, q.z);
        ncz_ = all_pairs_ ? 1 : static_cast<int>(top / wz_) + 2;
        if (all_pairs_) wz_ = kInf;
    } else {
        ncz_ = all_pairs_ ? 1 : ncells(box_.lz);
        wz_ = box_.lz / ncz_;
    }
    cell_head_.assign(static_cast<std::size_t>(ncx_) * ncy_ * ncz_, -1);
    // One image per pair needs 4 cells along an axis: neighbours in adjacent cells are then at
    // most 2 cells = half a box apart, so the nearest image now is the one that can collide
    // before either sphere leaves its cell. With 3 cells the other image can be nearer, and
    // a pair approaching inside its two cells would be missed; there, and with 1 cell, the
    // kernel tries the images within two box lengths. Listed neighbours are within 1 + 2 skin
    // now and the box is at least 3 (1 + skin) wide, so lists always need just one image.
    bool images = !nl_ && (ncx_ < kOneImageCells || ncy_ < kOneImageCells ||
                           (!box_.wall && ncz_ < kOneImageCells));
    mode_ = (g_ != 0.0 ? kModeGravity : 0) | (box_.wall ? kModeWall : 0) | (images ? kModeImages : 0) |
            (nl_ ? kModeLists : 0) | (sleep_.on() ? kModeSleep : 0);
}

void Engine::grow_z(int needed) {
    int grown = std::max(needed, ncz_ + ncz_ / 2 + 1);
    // Cells are indexed z-major, so new layers append without renumbering old cells.
    cell_head_.resize(static_cast<std::size_t>(ncx_) * ncy_ * grown, -1);
    ncz_ = grown;
    ++counts_.grow;
}

void Engine::cell_insert(int i) {
    int c = cell_index(kx_[i], ky_[i], kz_[i]);
    cell_of_[i] = c;
    prev_[i] = -1;
    next_[i] = cell_head_[c];
    if (next_[i] >= 0) prev_[next_[i]] = i;
    cell_head_[c] = i;
}

void Engine::cell_remove(int i) {
    int c = cell_of_[i];
    if (prev_[i] >= 0) next_[prev_[i]] = next_[i]; else cell_head_[c] = next_[i];
    if (next_[i] >= 0) prev_[next_[i]] = prev_[i];
}

void Engine::place_centre(int i, double x, double y, double z) {
    cx_[i] = x; cy_[i] = y; cz_[i] = z;
    // cells index the wrapped centre; the centre itself stays in the sphere's own frame
    Centre& w = wc_[i];
    w = {wrap(x, box_.lx), wrap(y, box_.ly), box_.wall ? z : wrap(z, box_.lz)};
    kx_[i] = std::min(ncx_ - 1, static_cast<int>(w.x / wx_));
    ky_[i] = std::min(ncy_ - 1, static_cast<int>(w.y / wy_));
    if (box_.wall) {
        int kz = std::max(0, static_cast<int>(z / wz_));
        if (kz >= ncz_) grow_z(kz + 2);
        kz_[i] = kz;
    } else {
        kz_[i] = std::min(ncz_ - 1, static_cast<int>(w.z / wz_));
    }
    cell_insert(i);
}

// Lists live in one pool, list_cap_ slots per sphere in storage order, so the spatial
// reorder of the spheres orders their lists too and no list is ever allocated on its own
// (separately allocated lists scatter over the heap as they are rebuilt; at N = 16000 that
// cost about 15 % of the bed's speed). A list that outgrows its slots doubles them all.
void Engine::list_grow(std::size_t needed) {
    std::size_t cap = list_cap_;
    while (cap < needed) cap *= 2;
    std::vector<Neighbour> pool(n_ * cap);
    for (std::size_t u = 0; u < n_; ++u)
        std::copy_n(list_pool_.begin() + u * list_cap_, list_len_[u], pool.begin() + u * cap);
    list_pool_.swap(pool);
    list_cap_ = cap;
}

void Engine::list_assign(int i, const std::vector<Neighbour>& entries) {
    if (entries.size() > list_cap_) list_grow(entries.size());
    std::copy(entries.begin(), entries.end(), list_pool_.begin() + static_cast<std::size_t>(i) * list_cap_);
    list_len_[i] = static_cast<int>(entries.size());
}

void Engine::list_push(int i, Neighbour entry) {
    if (static_cast<std::size_t>(list_len_[i]) == list_cap_) list_grow(list_cap_ + 1);
    list_pool_[static_cast<std::size_t>(i) * list_cap_ + list_len_[i]++] = entry;
}

void Engine::list_erase(int i, int j) {  // order kept: it decides exact ties, as before
    Neighbour* l = list_pool_.data() + static_cast<std::size_t>(i) * list_cap_;
    Neighbour* end = l + list_len_[i];
    Neighbour* at = std::find_if(l, end, [j](const Neighbour& e) { return e.j == j; });
    std::copy(at + 1, end, at);
    --list_len_[i];
}

// A listed pair's image in the spheres' own (unwrapped) frames. Frames never wrap during an
// advance, and listed spheres stay within 1 + 2 skin < L / 2 of each other, so it is the
// nearest image now for as long as the entry lives: the kernel needs no rounding.
inline Engine::Neighbour Engine::listed(int i, int j) const {
    auto image = [](double d, double inv) { return static_cast<int>(round_nearest(d * inv)); };
    return {j, image(cx_[j] - cx_[i], inv_lx_), image(cy_[j] - cy_[i], inv_ly_),
            box_.wall ? 0 : image(cz_[j] - cz_[i], inv_lz_)};
}

void Engine::build_list(int i, std::vector<Neighbour>& out) {
    // Lists need >= 3 cells per periodic axis (setup_grid), so each stencil cell is distinct
    // and a cell that wraps round the box carries its image as a shift of the wrapped centres.
    out.clear();
    const Stencil st = stencil(i);
    // stencil entry m of a periodic axis is offset m - 1; if it wrapped, its image is +-L
    auto shift = [](int k, int m, int cell, double l) {
        return k + m - 1 == cell ? 0.0 : (m == 0 ? -l : l);
    };
    const Centre ci = wc_[i];
    const double reach2 = reach2_;
    for (int a = 0; a < st.nz; ++a) {
        const double oz = (box_.wall ? 0.0 : shift(kz_[i], a, st.z[a], box_.lz)) - ci.z;
        for (int b = 0; b < st.ny; ++b) {
            const double oy = shift(ky_[i], b, st.y[b], box_.ly) - ci.y;
            for (int c = 0; c < st.nx; ++c) {
                const double ox = shift(kx_[i], c, st.x[c], box_.lx) - ci.x;
                for (int j = cell_head_[cell_index(st.x[c], st.y[b], st.z[a])]; j >= 0; j = next_[j]) {
                    const Centre& cj = wc_[j];
                    double dx = cj.x + ox, dy = cj.y + oy, dz = cj.z + oz;
                    if (dx * dx + dy * dy + dz * dz <= reach2 && j != i) out.push_back(listed(i, j));
                }
            }
        }
    }
}

void Engine::reorder() {
    // Spheres are stored in the order of a unit grid over their positions so that neighbours
    // sit close in memory (at N = 16000 the unsorted state falls out of cache). The grid does
    // not depend on the cell or list mode, so every mode sorts alike.
    double ux = std::max(1.0, std::floor(box_.lx)), uy = std::max(1.0, std::floor(box_.ly));
    std::vector<std::uint64_t> key(n_);
    for (std::size_t k = 0; k < n_; ++k) {
        const Particle& q = p_[k];
        auto gx = static_cast<std::uint64_t>(std::min(ux - 1.0, std::floor(q.x / box_.lx * ux)));
        auto gy = static_cast<std::uint64_t>(std::min(uy - 1.0, std::floor(q.y / box_.ly * uy)));
        auto gz = static_cast<std::uint64_t>(std::max(0.0, std::floor(q.z)));
        key[k] = (gz * static_cast<std::uint64_t>(uy) + gy) * static_cast<std::uint64_t>(ux) + gx;
    }
    std::vector<int> order(n_);
    for (std::size_t k = 0; k < n_; ++k) order[k] = static_cast<int>(k);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return key[a] < key[b]; });
    std::vector<Particle> p(n_);
    std::vector<double> last(n_);
    std::vector<std::uint32_t> count(n_);
    std::vector<int> ext(n_);
    std::vector<std::uint8_t> asleep(n_);
    for (std::size_t k = 0; k < n_; ++k) {
        int o = order[k];
        p[k] = p_[o], last[k] = last_collision_[o], count[k] = count_[o], ext[k] = ext_[o];
        asleep[k] = asleep_[o];
        int_[ext[k]] = static_cast<int>(k);
    }
    p_.swap(p); last_collision_.swap(last); count_.swap(count); ext_.swap(ext); asleep_.swap(asleep);
}

void Engine::rebuild() {
    // Restart the clocks: all spheres are synchronised at time_, so their local clocks become
    // 0. Absolute times are formed first and then differenced, exactly as a resume from
    // state() does, so an interrupted run continues bitwise.
    double now = clock0_ + time_;
    for (auto& q : p_) q.t = 0.0;
    for (auto& t : last_collision_) t = (clock0_ + t) - now;  // -inf stays -inf
    virial_t0_ = (clock0_ + virial_t0_) - now;
    clock0_ = now;
    time_ = 0.0;
    reorder();
    std::fill(cell_head_.begin(), cell_head_.end(), -1);
    if (nl_) {
        for (std::size_t u = 0; u < n_; ++u) {
            const Particle& q = p_[u];
            place_centre(static_cast<int>(u), q.x, q.y, q.z);
        }
        for (std::size_t u = 0; u < n_; ++u) {
            build_list(static_cast<int>(u), scratch_);
            list_assign(static_cast<int>(u), scratch_);
        }
    } else {
        place_spheres();
    }
    calendar_reset();
    if (sleep_.on()) chatter_.assign(n_, 0), held_since_.assign(n_, kInf);
    for (std::size_t u = 0; u < n_; ++u) predict(static_cast<int>(u));
    calendar_.finish(time_);
}

void Engine::place_spheres() {
    for (std::size_t u = 0; u < n_; ++u) {
        int i = static_cast<int>(u);
        const Particle& q = p_[i];
        kx_[i] = std::min(ncx_ - 1, static_cast<int>(q.x / wx_));
        ky_[i] = std::min(ncy_ - 1, static_cast<int>(q.y / wy_));
        if (box_.wall) {
            int kz = all_pairs_ ? 0 : std::max(0, static_cast<int>(q.z / wz_));
            if (kz >= ncz_) grow_z(kz + 2);
            kz_[i] = kz;
        } else {
            kz_[i] = std::min(ncz_ - 1, static_cast<int>(q.z / wz_));
        }
        img_[i] = Frames{0, 0, 0};
        cell_insert(i);
    }
}

void Engine::relist(int i) {
    const Particle& q = p_[i];
    double dt = time_ - q.t;
    double z = g_ != 0.0 ? q.z + (q.vz - 0.5 * g_ * dt) * dt : q.z + q.vz * dt;
    cell_remove(i);
    place_centre(i, q.x + q.vx * dt, q.y + q.vy * dt, z);
    // new list; keep the relation symmetric: j lists i exactly when i lists j
    std::vector<Neighbour>& fresh = scratch_;
    build_list(i, fresh);
    const Neighbour* old = list_begin(i);
    const int n_old = list_len_[i];
    ++epoch_;
    for (const Neighbour& nb : fresh) mark_[nb.j] = epoch_;
    for (int k = 0; k < n_old; ++k)
        if (mark_[old[k].j] != epoch_) list_erase(old[k].j, i);
    ++epoch_;
    for (int k = 0; k < n_old; ++k) mark_[old[k].j] = epoch_;
    for (const Neighbour& nb : fresh)
        if (mark_[nb.j] != epoch_) list_push(nb.j, {i, -nb.mx, -nb.my, -nb.mz});
    list_assign(i, fresh);
}

// The 27 cells round sphere i (fewer at the wall, or with one cell along an axis).
Engine::Stencil Engine::stencil(int i) const {
    Stencil st{};
    // neighbours along a periodic axis, wrapped without an integer division
    auto wrapped = [](int k, int d, int n) { k += d; return k < 0 ? k + n : (k >= n ? k - n : k); };
    for (int d = -1; d <= 1; ++d) {
        if (ncx_ > 1 || d == 0) st.x[st.nx++] = wrapped(kx_[i], d, ncx_);
        if (ncy_ > 1 || d == 0) st.y[st.ny++] = wrapped(ky_[i], d, ncy_);
        if (box_.wall) {
            int kz = kz_[i] + d;
            if (kz >= 0 && kz < ncz_) st.z[st.nz++] = kz;
        } else if (ncz_ > 1 || d == 0) {
            st.z[st.nz++] = wrapped(kz_[i], d, ncz_);
        }
    }
    return st;
}

}  // namespace edmd
