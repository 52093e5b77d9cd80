"""Scene files: parsing, validation (errors name file, key and value), round-trip, overrides, seeds."""

from pathlib import Path

import numpy as np
import pytest

from edmd.scene import Scene, SceneError, replica_seed, replica_seeds

ROOT = Path(__file__).resolve().parents[1]

GOOD = """\
name = "tiny"
[system]
n_particles = 20
phi_initial = 0.2
[restitution]
law = "power"
e0 = 0.5
u0 = 1.0
p = 1.0
[tapping]
amplitudes = [4.5, 6]
interval = 25.0
taps = 3
[ensemble]
replicas = 4
seed = 3
[trajectory]
taps = 50
burn_in = 10
amplitudes = [6.0]
[snapshots]
every = 2
replicas = [1]
[lammps]
stiffness = 1e5
restitution = 0.5
"""


def scene_with(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


def error_of(text: str, source="bad.toml") -> str:
    with pytest.raises(SceneError) as info:
        Scene.loads(text, source=source)
    return str(info.value)


# ---------------------------------------------------------------- shipped scenes
@pytest.mark.parametrize("path", sorted((ROOT / "scenes").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenes_load_and_round_trip(path):
    s = Scene.load(path)
    assert Scene.loads(s.to_toml()) == s
    assert s.source == str(path)


def test_paper_scene_states_the_papers_protocol():
    s = Scene.load(ROOT / "scenes" / "paper.toml")
    assert s.system.n_particles == 1000 and s.system.phi_initial == 0.2
    assert {4.5, 6.0, 6.5, 7.5, 7.9, 8.0} <= set(s.tapping.amplitudes)
    assert len(s.tapping.amplitudes) > 6  # "and more between them"
    assert s.ensemble.replicas == 50000
    assert s.trajectory is not None and s.trajectory.taps == 100000


# ---------------------------------------------------------------- parsing, defaults, round-trip
def test_defaults_are_filled_and_settle_time_defaults_to_interval():
    s = Scene.loads(GOOD)
    assert s.preparation.equilibration_collisions_per_particle == 50
    assert s.preparation.method == "insertion"
    assert s.preparation.initial_velocities == "zero"
    assert s.preparation.settle_time == 25.0 == s.tapping.interval
    assert s.tapping.bottom_layer_height == 1.0
    assert s.settling.rule == "converged"  # the settled state is the default measurement
    assert dict(s.settling.params) == {"check_every": 5.0, "window": 20.0, "tolerance": 1e-3,
                                       "kinetic_energy": 5e-3}
    assert s.system.gravity == 1.0
    assert s.tapping.amplitudes == (4.5, 6.0)  # ints accepted as floats
    assert isinstance(s.tapping.amplitudes[1], float)
    assert s.lammps == {"stiffness": 1e5, "restitution": 0.5}  # validated, kept as written


def test_round_trip_is_canonical_and_idempotent():
    s = Scene.loads(GOOD)
    text = s.to_toml()
    again = Scene.loads(text)
    assert again == s
    assert again.to_toml() == text
    # every effective value is written, including defaults
    assert "settle_time = 25.0" in text and "bottom_layer_height = 1.0" in text


def test_floats_round_trip_exactly():
    s = Scene.loads(scene_with("interval = 25.0", "interval = 0.1").replace("stiffness = 1e5", "stiffness = 1.2345678901234567e-300")
                    + '[settling]\nrule = "fixed"\n')
    assert Scene.loads(s.to_toml()).tapping.interval == 0.1
    assert Scene.loads(s.to_toml()).lammps["stiffness"] == 1.2345678901234567e-300


def test_scene_is_frozen():
    s = Scene.loads(GOOD)
    with pytest.raises(AttributeError):
        s.tapping.taps = 5


def test_load_names_the_file(tmp_path):
    p = tmp_path / "my scene.toml"
    p.write_text(GOOD)
    assert Scene.load(p).source == str(p)
    p.write_text(GOOD.replace("replicas = 4", "replicas = -4"))
    with pytest.raises(SceneError, match=r"my scene\.toml: \[ensemble\] replicas = -4: must be >= 1"):
        Scene.load(p)
    with pytest.raises(SceneError, match="cannot read"):
        Scene.load(tmp_path / "missing.toml")


# ---------------------------------------------------------------- errors name file, table.key and value
@pytest.mark.parametrize(
    "old,new,expect",
    [
        ("taps = 3", "taps = 3\ntapz = 4", r"bad\.toml: \[tapping\] tapz: unknown key"),
        ("[ensemble]", "[ensembel]", r"bad\.toml: unknown key or table 'ensembel'"),
        ("replicas = 4", "replicas = -1", r"bad\.toml: \[ensemble\] replicas = -1: must be >= 1"),
        ("replicas = 4", "replicas = 0", r"\[ensemble\] replicas = 0: must be >= 1"),
        ("replicas = 4", "replicas = 2.5", r"\[ensemble\] replicas = 2.5: must be an integer"),
        ("replicas = 4", "replicas = true", r"\[ensemble\] replicas = true: must be an integer"),
        ("replicas = 4", 'replicas = "4"', r"\[ensemble\] replicas = \"4\": must be an integer"),
        ("seed = 3", "seed = -3", r"\[ensemble\] seed = -3: must be >= 0"),
        ("amplitudes = [4.5, 6]", "amplitudes = [4.5, -6]", r"\[tapping\] amplitudes\[1\] = -6: must be >= 0"),
        ("amplitudes = [4.5, 6]", "amplitudes = []", r"\[tapping\] amplitudes = \[\]: must not be empty"),
        ("amplitudes = [4.5, 6]", "amplitudes = 6", r"\[tapping\] amplitudes = 6: must be a list"),
        ("amplitudes = [4.5, 6]", "amplitudes = [6, 6.0]", r"amplitudes must be distinct"),
        ("amplitudes = [4.5, 6]", 'amplitudes = [4.5, "x"]', r"\[tapping\] amplitudes\[1\] = \"x\": must be a number"),
        ("interval = 25.0", "interval = 0", r"\[tapping\] interval = 0: must be > 0"),
        ("interval = 25.0", "interval = nan", r"\[tapping\] interval = NaN: must be finite"),
        ("taps = 3", "taps = 0", r"\[tapping\] taps = 0: must be >= 1"),
        ("taps = 3", "taps = 3\nstop_when_settled = true", r"\[tapping\] stop_when_settled: no longer a key.*\[settling\]"),
        ("taps = 3", "taps = 3\nbottom_layer_height = -1", r"bottom_layer_height = -1: must be > 0"),
        ("taps = 3", "taps = 3\nsettle_kinetic_energy = 0", r"\[tapping\] settle_kinetic_energy: no longer a key"),
        ("[tapping]", "[settling]\nrule = \"wait\"\n[tapping]", r"\[settling\] rule = \"wait\": must be one of \"converged\", \"sleep\", \"fixed\""),
        ("[tapping]", "[settling]\ntolerance = -0.1\nwindow = 1.0\n[tapping]", r"\[settling\] tolerance = -0.1: must be > 0"),
        ("[tapping]", "[settling]\ntolerance = 0\nwindow = 1.0\n[tapping]", r"\[settling\] tolerance = 0: must be > 0"),
        ("[tapping]", "[settling]\nwindow = 40.0\n[tapping]", r"\[settling\] window = 40 is longer than \[tapping\] interval = 25"),
        ("[tapping]", "[preparation]\nsettle_time = 10.0\n[settling]\nwindow = 20.0\n[tapping]",
         r"\[settling\] window = 20 is longer than \[preparation\] settle_time = 10"),
        ("[tapping]", "[settling]\nwindow = 2.5\ncheck_every = 1.0\n[tapping]", r"\[settling\] converged rule window = 2.5 must be a whole number of check_every"),
        ("[tapping]", "[settling]\nrule = \"sleep\"\nsleep_speed = -0.1\n[tapping]", r"\[settling\] sleep_speed = -0.1: must be > 0"),
        ("[tapping]", "[settling]\nrule = \"sleep\"\nsupport_gap = 0.5\n[tapping]", r"\[settling\] sleep rule gap must be in \(0, 0.1\]"),
        ("[tapping]", "[settling]\nrule = \"sleep\"\nsleep_speed = 0.2\nwake_speed = 0.1\n[tapping]", r"\[settling\] sleep rule wake = 0.1 must be >= speed"),
        ("[tapping]", "[settling]\nsettle_window = 3\n[tapping]", r"\[settling\] settle_window: unknown key"),
        ("[tapping]", "[settling]\nrule = \"fixed\"\nsleep_speed = 0.1\n[tapping]", r"\[settling\] sleep_speed: applies to rule = \"sleep\" only"),
        ("[tapping]", "[settling]\nrule = \"sleep\"\nwindow = 5.0\n[tapping]", r"\[settling\] window: applies to rule = \"converged\" only"),
        ("n_particles = 20", "n_particles = 0", r"\[system\] n_particles = 0: must be >= 1"),
        ("phi_initial = 0.2", "phi_initial = 0", r"\[system\] phi_initial = 0: must be > 0"),
        ("phi_initial = 0.2", "phi_initial = 0.75", r"\[system\] phi_initial = 0.75: must be < 0.74"),
        ("phi_initial = 0.2", "phi_initial = 0.2\ngravity = -1", r"\[system\] gravity = -1: must be >= 0"),
        ("phi_initial = 0.2\n", "", r"bad\.toml: \[system\] phi_initial: required key is missing"),
        ("[tapping]", "[preparation]\nmethod = \"magic\"\n[tapping]",
         r"\[preparation\] method = \"magic\": must be one of \"insertion\", \"lattice\""),
        ("[tapping]", "[preparation]\ninitial_velocities = \"hot\"\n[tapping]", r"initial_velocities = \"hot\""),
        ("[tapping]", "[preparation]\nequilibration_collisions_per_particle = -1\n[tapping]",
         r"equilibration_collisions_per_particle = -1: must be >= 0"),
        ("burn_in = 10", "burn_in = 50", r"\[trajectory\] burn_in = 50: must be < \[trajectory\] taps = 50"),
        ("amplitudes = [6.0]\n[snapshots]", "amplitudes = [7.0]\n[snapshots]",
         r"\[trajectory\] amplitudes = \[7.0\]: amplitude 7 is not in \[tapping\] amplitudes"),
        ("replicas = [1]", "replicas = [4]", r"\[snapshots\] replicas = \[4\]: replica 4 is outside 0..3"),
        ("every = 2", "every = 0", r"\[snapshots\] every = 0: must be >= 1"),
        ("[lammps]\n", "[lammps]\n", None),  # sanity: unchanged text parses
        # the engine tables are validated when the scene loads, in the same style
        ("stiffness = 1e5", "stiffnes = 1e5", r"bad\.toml: \[lammps\] stiffnes: unknown key \(value 100000\.0\); known keys: "),
        ("stiffness = 1e5", "stiffness = -1", r"bad\.toml: \[lammps\] stiffness = -1: must be > 0"),
        ("stiffness = 1e5", "contact_time = 1e-2\nstiffness = 1e5",
         r"bad\.toml: \[lammps\] must give exactly one of contact_time and stiffness \(both given\)"),
        ("stiffness = 1e5", 'stiffness = 1e5\nsettle_check_interval = 0.1',
         r"bad\.toml: \[lammps\] settle_check_interval: applies to settle = \"kinetic_energy\" only"),
    ],
)
def test_bad_values_name_file_table_key_and_value(old, new, expect):
    text = scene_with(old, new)
    if expect is None:
        Scene.loads(text, source="bad.toml")
        return
    msg = error_of(text)
    assert msg.startswith("bad.toml: "), msg
    import re

    assert re.search(expect, msg), msg


def test_malformed_toml_names_the_file():
    msg = error_of(GOOD.replace("[tapping]", "[tapping"), source="scenes/x.toml")
    assert msg.startswith("scenes/x.toml: malformed TOML"), msg


def test_missing_table():
    msg = error_of(GOOD.replace("[ensemble]\nreplicas = 4\nseed = 3\n", ""))
    assert "bad.toml: missing required table [ensemble]" in msg


def test_restitution_errors_come_from_the_engine_wrapped_with_the_file():
    msg = error_of(scene_with("p = 1.0", "p = -1.0"))
    assert msg.startswith("bad.toml: [restitution] ") and "p" in msg
    msg = error_of(scene_with('law = "power"', 'law = "sticky"'))
    assert msg.startswith("bad.toml: [restitution] ") and "sticky" in msg
    msg = error_of(scene_with("p = 1.0", "p = 1.0\nq = 2.0"))
    assert msg.startswith("bad.toml: [restitution] ") and "q" in msg


def test_error_is_a_value_error():
    assert issubclass(SceneError, ValueError)


# ---------------------------------------------------------------- overrides
def test_overrides_are_recorded_in_the_effective_scene():
    s = Scene.loads(GOOD, source="good.toml")
    o = s.with_overrides(replicas=2, taps=7, amplitudes=[6.0, 8.0])
    assert (o.ensemble.replicas, o.tapping.taps, o.tapping.amplitudes) == (2, 7, (6.0, 8.0))
    text = o.to_toml()
    assert "replicas = 2" in text and "taps = 7" in text and "amplitudes = [6.0, 8.0]" in text
    assert Scene.loads(text) == o
    assert s.ensemble.replicas == 4  # the original is untouched
    # snapshot replicas beyond the new count are dropped; trajectory amplitude kept
    assert o.snapshots.replicas == (1,) and o.trajectory_amplitudes() == (6.0,)
    assert s.with_overrides(replicas=1).snapshots is None
    # a trajectory subset no longer among the amplitudes falls back to all of them
    assert s.with_overrides(amplitudes=[4.5]).trajectory_amplitudes() == (4.5,)


@pytest.mark.parametrize("kw,expect", [
    (dict(replicas=-3), r"good\.toml \(with command-line overrides\): \[ensemble\] replicas = -3: must be >= 1"),
    (dict(taps=0), r"\[tapping\] taps = 0: must be >= 1"),
    (dict(amplitudes=[-1.0]), r"\[tapping\] amplitudes\[0\] = -1.0: must be >= 0"),
    (dict(amplitudes=[]), r"\[tapping\] amplitudes = \[\]: must not be empty"),
])
def test_bad_overrides_are_scene_errors(kw, expect):
    s = Scene.loads(GOOD, source="good.toml")
    with pytest.raises(SceneError, match=expect):
        s.with_overrides(**kw)


# ---------------------------------------------------------------- seeds
def test_replica_seeds_follow_seedsequence_spawn_and_extend_stably():
    want = np.array([c.generate_state(1, np.uint64)[0] for c in np.random.SeedSequence(12345).spawn(6)],
                    dtype=np.uint64)
    got = replica_seeds(12345, 6)
    assert got.dtype == np.uint64 and np.array_equal(got, want)
    assert np.array_equal(replica_seeds(12345, 3), got[:3])  # more replicas only extend
    assert replica_seed(12345, 4) == int(want[4])
    assert len(set(got.tolist())) == 6
    # pinned values: the rule is part of the results' provenance and must not drift
    assert replica_seed(0, 0) == int(np.random.SeedSequence(0).spawn(1)[0].generate_state(1, np.uint64)[0])


def test_box_lengths_follow_phi_initial():
    s = Scene.loads(GOOD)
    lx, ly = s.box_lengths
    assert lx == ly
    assert abs(20 * np.pi / 6 / lx**3 - 0.2) < 1e-12
