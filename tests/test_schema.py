"""The scene schema declared once (edmd/schema.py): the docs' table of keys is generated from
the declarations, the canonical text of existing scenes is byte-identical, engine tables are
registered without edmd importing validation."""

import ast
from pathlib import Path

import pytest

from edmd import schema
from edmd.scene import Scene, SceneError

ROOT = Path(__file__).resolve().parents[1]


def test_docs_table_of_keys_is_the_generated_one():
    doc = (ROOT / "docs" / "scenes.md").read_text()
    assert schema.replace_keys_block(doc) == doc, (
        "docs/scenes.md's table of keys differs from the declarations: run "
        "`python -m edmd.schema --write docs/scenes.md`")


def test_every_declared_key_is_in_the_docs_and_every_table_is_declared():
    doc = (ROOT / "docs" / "scenes.md").read_text()
    for t in schema.tables():
        for k in t.keys:
            assert f"`{t.name + '.' if t.name else ''}{k.name}`" in doc
    assert {t.name for t in schema.tables()} >= {"", "system", "restitution", "preparation", "tapping",
                                                 "settling", "ensemble", "trajectory", "snapshots", "lammps",
                                                 "liggghts"}


@pytest.mark.parametrize("path", sorted((ROOT / "studies").glob("**/scene.toml")),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_canonical_text_written_before_the_schema_is_reproduced_byte_for_byte(path):
    # each study's scene.toml is Scene.to_toml() as the code before edmd/schema.py wrote it:
    # a store's stored scene text must be reproduced exactly, or --resume would refuse it
    assert Scene.load(path).to_toml() == path.read_text()


# Scene.to_toml() of the old code, byte for byte (sleep rule, snapshots, an engine table
# written in its own order, ints as floats): a store made before the schema resumes.
OLD_TEXT = '''\
name = "old"

[system]
n_particles = 20
phi_initial = 0.2
gravity = 1.0

[restitution]
law = "tc"
e = 0.5
t_c = 0.001

[preparation]
equilibration_collisions_per_particle = 10
initial_velocities = "zero"
method = "insertion"
settle_time = 5.0

[tapping]
amplitudes = [2.0, 4.0]
interval = 5.0
taps = 3
bottom_layer_height = 1.0

[settling]
rule = "sleep"
sleep_speed = 0.05
wake_speed = 0.2
support_gap = 0.01

[ensemble]
replicas = 2
seed = 5

[trajectory]
taps = 4
burn_in = 0
chunk_taps = 4
replica = 0

[snapshots]
every = 1
replicas = [1, 0]
amplitudes = [4.0]

[lammps]
stiffness = 100000.0
settle = "kinetic_energy"
settle_kinetic_energy = 1e-07
contact_model = "hooke"
'''


def test_old_canonical_text_round_trips_unchanged():
    s = Scene.loads(OLD_TEXT)
    assert s.to_toml() == OLD_TEXT
    short = OLD_TEXT.replace("gravity = 1.0\n", "").replace("bottom_layer_height = 1.0\n", "") \
        .replace("sleep_speed = 0.05\n", "").replace("support_gap = 0.01\n", "").replace("burn_in = 0\n", "")
    assert Scene.loads(short).to_toml() == OLD_TEXT  # the defaults come back, in their places


def test_old_store_resumes(tmp_path, tiny_scene_text):
    from edmd.ensemble import run_ensemble

    text = tiny_scene_text
    path = tmp_path / "old.h5"
    run_ensemble(Scene.loads(text), path, quiet=True, log=lambda *a: None, stop_after=1)
    # the stored text is what the old code wrote for this scene (pinned), so it resumes
    import h5py

    with h5py.File(path, "r") as f:
        stored = f["scene_text"][()].decode()
    assert stored == Scene.loads(stored).to_toml()
    summary = run_ensemble(Scene.loads(text), path, resume=True, quiet=True, log=lambda *a: None)
    assert summary.units_run > 0


def test_engine_tables_are_registered_not_imported_by_edmd():
    lammps = schema.table("lammps")
    assert lammps.engine == "lammps" and lammps.canonical == "given"
    for py in (ROOT / "edmd").glob("*.py"):
        tree = ast.parse(py.read_text())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            assert not any(n.split(".")[0] in ("validation", "tapsuite") for n in names), py


def test_one_message_style_for_core_and_engine_tables():
    base = Scene.load(ROOT / "scenes" / "demo.toml").to_toml()
    for old, new, want in [
        ("replicas = 24", "replicas = 0", "x.toml: [ensemble] replicas = 0: must be >= 1"),
        ("timestep_fraction = 0.05", "timestep_fraction = 2", "x.toml: [lammps] timestep_fraction = 2: must be <= 1"),
        ("timestep_fraction = 0.05", "timestep_fractoin = 0.05", "x.toml: [lammps] timestep_fractoin: unknown key"),
    ]:
        assert old in base
        with pytest.raises(SceneError) as info:
            Scene.loads(base.replace(old, new), source="x.toml")
        assert str(info.value).startswith(want), str(info.value)


def test_declared_defaults_are_the_protocol_defaults():
    import inspect

    from edmd import protocol

    sig = inspect.signature(protocol.prepare_bed).parameters
    assert sig["gravity"].default == schema.default("system", "gravity")
    assert sig["method"].default == schema.default("preparation", "method")
    assert sig["equilibration_collisions_per_particle"].default == \
        schema.default("preparation", "equilibration_collisions_per_particle")
    assert inspect.signature(protocol.run_taps).parameters["layer_height"].default == \
        schema.default("tapping", "bottom_layer_height")
