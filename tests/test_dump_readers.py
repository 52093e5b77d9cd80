"""Snapshot dumps in other people's readers: the diameter column, the tap index as the
timestep, MDAnalysis with z open (validation.structure.load_dump_open_z) and OVITO (optional:
`pip install ovito`, skipped when absent)."""
import warnings

import numpy as np
import pytest

from edmd.snapshots import bed_box, write_dump
from validation.structure import load_dump, load_dump_open_z, pairs_within

mda = pytest.importorskip("MDAnalysis")
from MDAnalysis.lib.distances import self_capped_distance  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def naive_universe(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return mda.Universe(str(path), format="LAMMPSDUMP")


def mda_pairs(u, cutoff):
    return len(self_capped_distance(u.atoms.positions, cutoff, box=u.dimensions)[0])


def stacked_bed():
    """Two 3x3 layers on a periodic 3x3 floor, plus one sphere right above a floor sphere at the
    top: in a periodic z of the shrink-wrapped height they would touch (distance 1.0)."""
    xy = np.array([(x + 0.5, y + 0.5) for x in range(3) for y in range(3)], dtype=float)
    layers = [np.column_stack([xy, np.full(9, z)]) for z in (0.5, 1.5)]
    top = np.array([[0.5, 0.5, 3.25]])  # floor sphere (0.5, 0.5, 0.5); box top 3.75
    return np.vstack(layers + [top]), (3.0, 3.0, None)


def test_diameter_column_and_tap_index_read_back(tmp_path):
    pos, box = stacked_bed()
    path = tmp_path / "bed.dump"
    write_dump(path, [(t, pos + [0, 0, 0.01 * t], *bed_box(box, pos + [0, 0, 0.01 * t]), np.zeros_like(pos))
                      for t in (0, 8, 16)])
    header = path.read_text().splitlines()[8]
    assert header == "ITEM: ATOMS id type x y z vx vy vz diameter"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(str(path), format="LAMMPSDUMP", additional_columns=["diameter"])
    assert [int(ts.data["step"]) for ts in u.trajectory] == [0, 8, 16]  # ITEM: TIMESTEP = tap index
    assert np.all(u.trajectory[0].data["diameter"] == 1.0) and len(u.atoms) == 19


def test_open_z_pair_count_matches_brute_force_where_the_naive_universe_does_not(tmp_path):
    pos, box = stacked_bed()
    path = tmp_path / "bed.dump"
    write_dump(path, [(0, pos, *bed_box(box, pos), None)])
    truth = pairs_within(pos, box[:2], 1.05)
    assert truth == 2 * 18 + 9  # 18 bonds in each periodic 3x3 layer, 9 between the layers
    naive = mda_pairs(naive_universe(path), 1.05)
    assert naive == truth + 1, "the shrink-wrapped periodic z pairs the top sphere with the floor sphere"
    for cutoff in (1.05, 1.5, 3.0):
        u = load_dump_open_z(path, cutoff=cutoff)
        assert mda_pairs(u, cutoff) == pairs_within(pos, box[:2], cutoff), cutoff
        assert u.dimensions[2] == pytest.approx(3.75 + cutoff)
    with pytest.raises(ValueError, match="cutoff must be a positive distance"):
        load_dump_open_z(path, cutoff=0)


def test_open_z_on_a_real_bed(tmp_path):
    """The prepared bed of a small scene (settled under gravity on the wall)."""
    from edmd.ensemble import prepare_scene_bed
    from edmd.scene import Scene

    scene = Scene.loads("""
[system]
n_particles = 60
phi_initial = 0.2
[restitution]
law = "power"
e0 = 0.5
u0 = 1.0
p = 2.0
[preparation]
equilibration_collisions_per_particle = 20
settle_time = 60.0
[settling]
rule = "fixed"
[tapping]
amplitudes = [2.0]
interval = 5.0
taps = 1
[ensemble]
replicas = 1
seed = 2012
""")
    sim = prepare_scene_bed(scene, 7)
    pos = np.asarray(sim.positions)
    path = tmp_path / "real.dump"
    write_dump(path, [(0, pos, *bed_box(sim.box, pos), None)])
    truth = pairs_within(pos, sim.box[:2], 1.05)
    assert truth > len(pos)  # a packed bed: more contacts than spheres
    assert mda_pairs(load_dump_open_z(path), 1.05) == truth
    assert np.allclose(load_dump(path).atoms.positions, pos, atol=1e-5)


def test_ovito_reads_particle_count_radii_box_and_tap(tmp_path):
    ovito_io = pytest.importorskip("ovito.io", reason="OVITO is optional: pip install ovito (or .[ovito])")
    pos, box = stacked_bed()
    path = tmp_path / "bed.dump"
    vel = np.arange(pos.size, dtype=float).reshape(pos.shape) / 10
    write_dump(path, [(0, pos, *bed_box(box, pos), vel), (8, pos, *bed_box(box, pos), vel)])
    pipeline = ovito_io.import_file(str(path))
    assert pipeline.source.num_frames == 2
    data = pipeline.compute(1)
    assert data.particles.count == len(pos)
    np.testing.assert_array_equal(np.asarray(data.particles["Radius"]), np.full(len(pos), 0.5))
    np.testing.assert_allclose(np.asarray(data.particles.positions), pos)
    np.testing.assert_allclose(np.asarray(data.particles["Velocity"]), vel)
    assert tuple(data.cell.pbc) == (True, True, False)  # pp pp fm: z is open in OVITO
    np.testing.assert_allclose(np.asarray(data.cell[:, 2]), [0, 0, 3.75])
    assert data.attributes["Timestep"] == 8  # the tap index
