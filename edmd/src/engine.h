// Event-driven molecular dynamics of smooth, monodisperse hard spheres.
//
// Units: diameter 1, mass 1, gravity g along -z. x and y are periodic; z is either
// periodic (bulk fluid) or bounded below by a hard wall at centre height 1/2 with
// an open top (the bed). The engine owns the hot loop only; validation, defaults
// and the user's vocabulary live in the Python façade (edmd/simulation.py).
//
// Design notes (why, not what):
// * State is the source of truth: (position, velocity, clock) per particle. Cells,
//   image counters and the event calendar are caches, rebuilt from the state at the
//   start of every advance(), so a run resumed from state() is bitwise identical to
//   an uninterrupted one.
// * Every predicted event time is a function of the particles' own states only
//   (never of the moment the prediction is made), and cell crossings do not rebase
//   a particle's clock. Hence the cell-list engine and the all-pairs reference make
//   bitwise identical trajectories, which is what the brute-force test checks.
// * Event detection follows Bannerman, Strobl, Formella & Poeschel, Comput. Part.
//   Mech. 1, 191 (2014): overlapping-and-approaching pairs collide at once,
//   receding ones never; parabola roots are taken in cancellation-free forms; a
//   cell crossing at an apex is predicted for the descending branch.
#pragma once

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "calendar.h"
#include "restitution.h"

namespace edmd {

enum EventKind : std::uint8_t { kNone = 0, kPair = 1, kWall = 2, kCell = 3 };

struct Box {
    double lx = 1.0, ly = 1.0, lz = 1.0;  // lz is ignored when wall is true
    bool wall = false;                    // true: hard wall at z = 0, open top
};

struct EventRecord {
    double t;
    std::int32_t i, j;  // j = -1 for wall and cell events
    std::uint8_t kind;
};

// Raised when an advance would exceed its event cap (inelastic collapse, chattering).
class CollapseError : public std::runtime_error {
    using std::runtime_error::runtime_error;
};

struct Counts {
    std::uint64_t pair = 0, wall = 0, cell = 0, stale = 0, grow = 0, sleep = 0, wake = 0;
    std::uint64_t total() const { return pair + wall + cell + stale; }
};

// Sleeping spheres (after DynamO's idea; rule and evidence in docs/settling.md). A sphere
// falls asleep when, just after touching a static support (the wall or a sleeping sphere),
// its speed is below `speed` and the static contacts within `gap` hold it against gravity
// (the wall, or contact normals whose cone contains the vertical). A sleeper is static: no
// velocity, no gravity, infinite mass for gentle hits. An impact faster than `wake` wakes
// it, and with it, recursively, every sleeper resting on a woken sphere. A moving sphere
// leaves a static support at no less than `hop`, so a sphere woken in contact is never a
// resting contact (which event-driven dynamics cannot represent). speed = 0: no sleeping,
// and the engine is the plain one, bitwise.
struct SleepRule {
    double speed = 0.0, wake = 0.0, gap = 0.0, hop = 0.0;
    bool on() const { return speed > 0.0; }
};

// First tau >= tau0 at which |d + w tau - h tau^2 z|^2 = 1 is entered from outside (a moving
// sphere under gravity, h = g/2, meets a static one; d, w: its offset and velocity at tau =
// 0), or tau0 if it overlaps and approaches there; infinity if never.
double static_contact(const double d[3], const double w[3], double h, double tau0);

class Engine {
public:
    // pos, vel: n x 3 row-major. last_collision may be null (all -inf).
    // skin > 0: neighbour lists of spheres whose list centres lie within 1 + skin, valid while
    // each sphere stays inside a cube of half-width skin / (2 sqrt 3) around its centre
    // (after Smallenburg 2022); skin = 0: the 27-cell stencil around the sphere's own cell.
    Engine(std::size_t n, const double* pos, const double* vel, Box box, double gravity,
           Restitution law, double time, const double* last_collision, bool all_pairs,
           double skin = 0.0);

    // Advance the system to time() + dt; returns the number of events processed.
    // With until_asleep (and sleeping on), stop as soon as every sphere sleeps.
    std::uint64_t advance(double dt, std::uint64_t cap, bool until_asleep = false);
    // Advance by k steps of dt as one event loop, observing the spheres at the end of every
    // step without stopping there (no synchronisation, no rebuild: a stop's rounding would
    // perturb the trajectory, and its rebuild costs more than the step's events in a settled
    // bed). lowest (n, the caller's order) is lowered in place to each sphere's z at every
    // sample; samples (k x 3) gets each sample's highest z, mean z and kinetic energy. The
    // final state is advance(dt * k)'s, bitwise.
    std::uint64_t advance_observed(double dt, std::size_t k, std::uint64_t cap, double* lowest, double* samples);
    // Advance until n_pair more pair collisions have happened (bulk equilibration).
    std::uint64_t advance_collisions(std::uint64_t n_pair, std::uint64_t cap);
    // Add `amplitude` to v_z of every sphere with centre z < layer_height.
    // (With sleeping on, a tap wakes every sphere first.)
    std::size_t tap(double amplitude, double layer_height);

    void set_sleep(SleepRule rule);
    std::size_t awake() const { return n_awake_; }
    void copy_asleep(std::uint8_t* out) const;   // n flags, the caller's order
    void set_asleep(const std::uint8_t* in);     // sleepers get zero velocity

    std::size_t size() const { return n_; }
    double time() const { return clock0_ + time_; }
    void copy_positions(double* out) const;   // n x 3
    void copy_velocities(double* out) const;  // n x 3
    void copy_last_collision(double* out) const;
    double kinetic_energy() const;
    double potential_energy() const;
    double max_z() const;
    double mean_z() const;
    const Counts& counts() const { return counts_; }
    double max_overlap() const { return max_overlap_; }
    // Collision virial sum_c r_ij . dp_i and the time it was accumulated over.
    double virial() const { return virial_; }
    double virial_time() const { return time_ - virial_t0_; }
    void reset_virial() { virial_ = 0.0; virial_t0_ = time_; }
    std::size_t cells_z() const { return ncz_; }
    // The paired (SSE2) list kernel, or the scalar one: the same trajectories bitwise (kernels.h);
    // the switch is there for the benchmark's in-process baseline and the tests that check it.
    // Where the paired kernel is not compiled in (non-x86-64 builds) it reads false and stays so.
    void set_paired_kernel(bool on) { paired_ = on && paired_available(); }
    bool paired_kernel() const { return paired_; }
    static bool paired_available();
    bool neighbour_lists() const { return nl_; }

    void record_events(std::size_t max_records) { log_max_ = max_records; log_.clear(); }
    const std::vector<EventRecord>& event_log() const { return log_; }

private:
    struct Particle { double x, y, z, vx, vy, vz, t; };
    struct Event { double t; std::int32_t partner; std::uint32_t partner_count; std::uint8_t kind; std::int8_t axis; };

    // state
    std::size_t n_;
    std::vector<Particle> p_;
    std::vector<double> last_collision_;
    Box box_;
    double g_;
    Restitution law_;
    double time_;        // since clock0_: every advance restarts the clocks near zero, so a
    double clock0_ = 0.0; // 1e5-tap trajectory (t ~ 2e6) keeps the precision of its first tap
    bool all_pairs_;
    SleepRule sleep_;
    std::vector<std::uint8_t> asleep_;
    std::size_t n_awake_;

    // caches: cells (linked lists), image counters, calendar
    int ncx_ = 1, ncy_ = 1, ncz_ = 1;
    double wx_ = 1, wy_ = 1, wz_ = 1;
    std::vector<int> cell_head_, next_, prev_, cell_of_;
    std::vector<int> kx_, ky_, kz_;
    struct Frames { int x, y, z; };  // box lengths a sphere has crossed since the last rebuild
    std::vector<Frames> img_;
    std::vector<std::uint32_t> count_;
    std::vector<int> ext_, int_;  // storage order <-> the caller's order (see reorder())
    std::vector<Event> ev_;     // earliest collision (pair or wall) of each sphere
    std::vector<Event> cross_;  // its next cell crossing (kept apart so a crossing only scans the new face)
    double inv_lx_ = 1, inv_ly_ = 1, inv_lz_ = 1;
    Calendar calendar_;         // key of sphere i: min(ev_[i].t, cross_[i].t)

    // neighbour lists (nl_): list centres, the cells index the centres instead of the spheres
    bool nl_ = false;
    bool paired_ = paired_available();
    double skin_ = 0.0, half_ = 0.0, reach2_ = 1.0;
    std::vector<double> cx_, cy_, cz_;
    struct Centre { double x, y, z; };
    std::vector<Centre> wc_;       // the centres wrapped into the box, for building lists
    struct Neighbour { int j, mx, my, mz; };  // a listed sphere and its image (see listed())
    std::vector<Neighbour> list_pool_;  // list_cap_ entries per sphere (see list_grow)
    std::vector<int> list_len_;
    std::size_t list_cap_ = 0;
    std::vector<Neighbour> scratch_;
    const Neighbour* list_begin(int i) const { return list_pool_.data() + static_cast<std::size_t>(i) * list_cap_; }
    void list_grow(std::size_t needed);
    void list_assign(int i, const std::vector<Neighbour>& entries);
    void list_push(int i, Neighbour entry);
    void list_erase(int i, int j);
    std::vector<std::uint32_t> mark_;
    std::uint32_t epoch_ = 0;

    // diagnostics
    Counts counts_;
    double max_overlap_ = 0.0;
    double virial_ = 0.0, virial_t0_ = 0.0;
    std::vector<EventRecord> log_;
    std::size_t log_max_ = 0;
    std::vector<std::int32_t> recent_;  // ring of recent event participants, for error messages
    std::size_t recent_pos_ = 0;

    void setup_grid();
    void rebuild();
    void place_spheres();  // cells of the spheres themselves (no lists)
    void reorder();
    void sync_all(double t);
    void observe(double t, double* lowest, double* sample) const;  // the spheres at t, read only
    void rebase(int i, double t);
    int cell_index(int kx, int ky, int kz) const { return (kz * ncy_ + ky) * ncx_ + kx; }
    void cell_insert(int i);
    void cell_remove(int i);
    void grow_z(int needed_layers);

    // flags of the pair kernel: geometry (fixed per engine) and whether the predicted sphere's
    // clock is the current time (see predict)
    enum : int { kModeGravity = 1, kModeWall = 2, kModeImages = 4, kModeCurrent = 8, kModeLists = 16,
                 kModeSleep = 32, kModeCount = 64 };
    int mode_ = 0;
    struct Frame { double lx, ly, lz, inv_lx, inv_ly, inv_lz, time, g; };
    Frame frame() const { return {box_.lx, box_.ly, box_.lz, inv_lx_, inv_ly_, inv_lz_, time_, g_}; }
    int kernel_mode(int i) const;
    void predict(int i);
    struct Stencil { int x[3], y[3], z[3], nx, ny, nz; };
    Stencil stencil(int i) const;  // the 27 cells (fewer at the wall or with one cell per axis; neighbours.cpp)
    template <int M> void scan(int i, const Stencil& st, Event& best) const;
    template <int M> void predict_pairs(int i, Event& best) const;
    struct Best { double t; int j; };  // the earliest pair event so far (j = -1: none yet)
    template <int M> void pair_event(const Frame& f, const Particle& a, int j, Best& best, const Neighbour* nb) const;
    template <int M> void pair_event2(const Frame& f, const Particle& a, const Neighbour* nb, Best& best) const;
    template <int M, class F> void each_image(const Frame& f, double dx, double dy, double dz, double mx,
                                              double my, double mz, F&& image) const;
    template <int M> void visit(const Frame& f, const Particle& a, int i, int j, bool ai, Best& best,
                                const Neighbour* nb) const;
    void schedule(int i);
    void wall_event(int i, Event& best) const;
    void cell_event(int i, Event& best) const;

    void do_pair(int i, int j, double t);
    // sleeping (sleep.cpp)
    template <int M> void static_pair(const Frame& f, int mover, int fixed, Best& best, int j,
                                      const Neighbour* nb, bool mover_is_i) const;
    void do_static_pair(int mover, int fixed, double t);
    void collide(int i, int j, double t);  // the two-body collision, spheres at time t
    void offset_now(int i, int j, double d[3]) const;  // r_i - r_j, nearest image, at time_
    template <class F> void for_neighbours(int i, F f);
    bool supported(int i);
    void maybe_sleep(int i);
    void fall_asleep(int i);
    bool chatter(int i, double t);
    static constexpr std::uint32_t kJamEvents = 64;
    static constexpr double kHoldTime = 1.0;  // time units: a fall of half a diameter
    std::vector<double> held_since_;      // since when a slow sphere has been held (reset per advance)
    std::vector<std::uint32_t> chatter_;  // static contacts in a row at one instant (reset per advance)
    void wake(int i);
    void wake_cascade(int i, std::vector<int>& woken);
    std::vector<int> woken_;
    void do_wall(int i, double t);
    void do_cell(int i, int axis);
    void do_exit(int i);
    void relist(int i);  // a new list centre at the sphere's position now
    void place_centre(int i, double x, double y, double z);
    Neighbour listed(int i, int j) const;
    void build_list(int i, std::vector<Neighbour>& out);
    bool step(double t_end, bool& was_pair);  // false when the next event is beyond t_end
    [[noreturn]] void collapse(std::uint64_t events, double t_target, bool frozen) const;
    // The checks after each event of an advance: the cap, and time standing still.
    struct Guard {
        std::uint64_t events = 0, frozen = 0;
        double last;
    };
    void guard(Guard& g, std::uint64_t cap, double t_target) const;
    void note(std::int32_t i, std::int32_t j);

    void calendar_reset();  // all events cleared; keys recorded until calendar_.finish()
};

// Random sequential insertion of n non-overlapping unit spheres in a periodic cube of
// side l. Deterministic in seed (xoshiro256**). Throws std::runtime_error when
// max_attempts is exhausted.
void random_insertion(std::size_t n, double l, std::uint64_t seed, std::uint64_t max_attempts,
                      double* out);

}  // namespace edmd
