// The one translation file between the C++ engine and Python (module edmd._core).
// Arrays handed out are fresh copies owned by a capsule, so nothing a later step
// does can change an array the user already holds.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>
#include <nanobind/stl/array.h>

#include <cstring>
#include <memory>

#include "engine.h"

namespace nb = nanobind;
using namespace nb::literals;
using edmd::Engine;

using In3 = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using In1 = nb::ndarray<const double, nb::shape<-1>, nb::c_contig, nb::device::cpu>;

namespace {
template <class Fill>
nb::ndarray<nb::numpy, double> owned(std::size_t rows, std::size_t cols, Fill fill) {
    std::size_t size = rows * (cols ? cols : 1);
    std::unique_ptr<double[]> buffer(new double[size ? size : 1]);
    fill(buffer.get());  // may throw (an advance that collapses): the buffer is freed
    double* data = buffer.release();
    nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<double*>(p); });
    if (cols) return nb::ndarray<nb::numpy, double>(data, {rows, cols}, owner);
    return nb::ndarray<nb::numpy, double>(data, {rows}, owner);
}
}  // namespace

NB_MODULE(_core, m) {
    m.doc() = "EDMD engine core (private; use edmd.Simulation)";
    nb::exception<edmd::CollapseError>(m, "CollapseError", PyExc_RuntimeError);

    // The restitution law: one object from Python to the kernel (restitution.h holds each law).
    nb::enum_<edmd::Law>(m, "Law")
        .value("constant", edmd::Law::Constant)
        .value("threshold", edmd::Law::Threshold)
        .value("power", edmd::Law::Power)
        .value("tc", edmd::Law::TC)
        .value("table", edmd::Law::Table);
    nb::class_<edmd::Restitution>(m, "Restitution")
        .def(nb::init<>())
        .def_rw("law", &edmd::Restitution::law)
        .def_rw("e", &edmd::Restitution::e)
        .def_rw("u_c", &edmd::Restitution::u_c)
        .def_rw("e0", &edmd::Restitution::e0)
        .def_rw("u0", &edmd::Restitution::u0)
        .def_rw("p", &edmd::Restitution::p)
        .def_rw("t_c", &edmd::Restitution::t_c)
        .def_rw("table_u", &edmd::Restitution::table_u)
        .def_rw("table_e", &edmd::Restitution::table_e)
        .def_prop_ro("table_slope", [](const edmd::Restitution& r) { return r.table_slope; })
        .def("prepare", &edmd::Restitution::prepare)
        .def("coefficient", &edmd::Restitution::coefficient, "u"_a, "recent"_a = false)
        .def("describe", &edmd::Restitution::describe);

    nb::class_<Engine>(m, "Engine")
        .def("__init__",
             [](Engine* self, In3 pos, In3 vel, double lx, double ly, double lz, bool wall, double g,
                const edmd::Restitution& law, double time, In1 last_collision, bool all_pairs, double skin) {
                 edmd::Box box{lx, ly, lz, wall};
                 new (self) Engine(pos.shape(0), pos.data(), vel.data(), box, g, law, time,
                                   last_collision.shape(0) ? last_collision.data() : nullptr, all_pairs,
                                   skin);
             },
             "positions"_a, "velocities"_a, "lx"_a, "ly"_a, "lz"_a, "wall"_a, "gravity"_a, "restitution"_a,
             "time"_a, "last_collision"_a, "all_pairs"_a, "skin"_a = 0.0)
        .def("advance", &Engine::advance, "dt"_a, "cap"_a, "until_asleep"_a = false,
             nb::call_guard<nb::gil_scoped_release>())
        .def("set_sleep",
             [](Engine& e, double speed, double wake, double gap, double hop) {
                 e.set_sleep(edmd::SleepRule{speed, wake, gap, hop});
             },
             "speed"_a, "wake"_a, "gap"_a, "hop"_a)
        .def_prop_ro("awake", &Engine::awake)
        .def("asleep", [](const Engine& e) {
            auto* data = new std::uint8_t[e.size() ? e.size() : 1];
            e.copy_asleep(data);
            nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<std::uint8_t*>(p); });
            return nb::ndarray<nb::numpy, std::uint8_t>(data, {e.size()}, owner);
        })
        .def("set_asleep", [](Engine& e, nb::ndarray<const std::uint8_t, nb::shape<-1>, nb::c_contig, nb::device::cpu> a) {
            if (a.shape(0) != e.size()) throw std::invalid_argument("asleep must have one flag per sphere");
            e.set_asleep(a.data());
        }, "asleep"_a)
        .def("advance_observed",
             [](Engine& e, double dt, std::size_t k, std::uint64_t cap, In1 start) {
                 if (start.shape(0) != e.size()) throw std::invalid_argument("start must have one height per sphere");
                 std::uint64_t events = 0;
                 auto lowest = owned(e.size(), 0, [&](double* d) { std::memcpy(d, start.data(), e.size() * sizeof(double)); });
                 double* low = static_cast<double*>(lowest.data());
                 auto samples = owned(k, 3, [&](double* d) {
                     nb::gil_scoped_release release;
                     events = e.advance_observed(dt, k, cap, low, d);
                 });
                 return nb::make_tuple(events, lowest, samples);
             },
             "dt"_a, "k"_a, "cap"_a, "start"_a)
        .def("advance_collisions", &Engine::advance_collisions, "n_pair"_a, "cap"_a,
             nb::call_guard<nb::gil_scoped_release>())
        .def("tap", &Engine::tap, "amplitude"_a, "layer_height"_a)
        .def_prop_ro("n", &Engine::size)
        .def_prop_ro("time", &Engine::time)
        .def_prop_ro("kinetic_energy", &Engine::kinetic_energy)
        .def_prop_ro("potential_energy", &Engine::potential_energy)
        .def_prop_ro("max_z", &Engine::max_z)
        .def_prop_ro("mean_z", &Engine::mean_z)
        .def_prop_ro("max_overlap", &Engine::max_overlap)
        .def_prop_ro("virial", &Engine::virial)
        .def_prop_ro("virial_time", &Engine::virial_time)
        .def_prop_ro("cells_z", &Engine::cells_z)
        .def_prop_ro("neighbour_lists", &Engine::neighbour_lists)
        .def_prop_rw("paired_kernel", &Engine::paired_kernel, &Engine::set_paired_kernel)
        .def_static("paired_available", &Engine::paired_available)
        .def("reset_virial", &Engine::reset_virial)
        .def("counts", [](const Engine& e) {
            const auto& c = e.counts();
            nb::dict d;
            d["pair"] = c.pair; d["wall"] = c.wall; d["cell"] = c.cell; d["stale"] = c.stale;
            d["grow"] = c.grow; d["sleep"] = c.sleep; d["wake"] = c.wake;
            return d;
        })
        .def("positions", [](const Engine& e) { return owned(e.size(), 3, [&](double* d) { e.copy_positions(d); }); })
        .def("velocities", [](const Engine& e) { return owned(e.size(), 3, [&](double* d) { e.copy_velocities(d); }); })
        .def("last_collision", [](const Engine& e) { return owned(e.size(), 0, [&](double* d) { e.copy_last_collision(d); }); })
        .def("record_events", &Engine::record_events, "max_records"_a)
        .def("event_log", [](const Engine& e) {
            const auto& log = e.event_log();
            std::size_t k = log.size();
            auto t = owned(k, 0, [&](double* d) { for (std::size_t r = 0; r < k; ++r) d[r] = log[r].t; });
            auto ij = owned(k, 3, [&](double* d) {
                for (std::size_t r = 0; r < k; ++r) d[3 * r] = log[r].kind, d[3 * r + 1] = log[r].i, d[3 * r + 2] = log[r].j;
            });
            return nb::make_tuple(t, ij);
        });

    // test hook: the static-contact root (sleep.cpp), checked against a brute-force search
    m.def("static_contact",
          [](std::array<double, 3> d, std::array<double, 3> w, double h, double tau0) {
              return edmd::static_contact(d.data(), w.data(), h, tau0);
          },
          "d"_a, "w"_a, "h"_a, "tau0"_a);

    m.def("random_insertion",
          [](std::size_t n, double l, std::uint64_t seed, std::uint64_t max_attempts) {
              double* data = new double[3 * (n ? n : 1)];
              try {
                  nb::gil_scoped_release release;
                  edmd::random_insertion(n, l, seed, max_attempts, data);
              } catch (...) {
                  delete[] data;
                  throw;
              }
              nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<double*>(p); });
              return nb::ndarray<nb::numpy, double>(data, {n, 3}, owner);
          },
          "n"_a, "l"_a, "seed"_a, "max_attempts"_a);
}
