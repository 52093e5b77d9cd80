"""The commands the README and docs/running.md show, run as written (scaled down), so that
the documentation stays true.

Every ```bash block of those files is read; each `tapsuite ...` (or `.venv/bin/tapsuite
...`) command in it is run in order, in a fresh folder, with the real command line except:

* the shipped scenes it names (`scenes/demo.toml`, `scenes/paper.toml`, the placeholder
  `SCENE`) are tiny stand-ins derived from the shipped files: the same amplitudes,
  trajectory and snapshot amplitudes, restitution law and [lammps] table, but 20 spheres,
  2 replicas x 2 taps and a short fixed interval (so a documented `--amplitude` that the
  shipped scene cannot run still fails here);
* `--replicas`, `--taps`, `--trajectory-taps` are capped at 3, `--partitions` and `--beds` at 2;
* `tapsuite demo` gets `--scene scenes/demo.toml` (the stand-in);
* the documented lines are alternatives as much as a sequence: a command whose `-o`
  output exists and that has neither `--resume` nor `--force` starts without it.

The default suite runs the EDMD commands, those with `--scheduler-file` against a one-worker
LocalCluster that writes the scheduler file they name (its path replaced by the test's);
the LAMMPS, Dask-scheduler, partition, compare, sweep and demo lines run with `-m slow` (the demo on a tiny scene is also
tests/test_cli.py's, the shipped demo tests/test_cli.py's slow test).
"""

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from edmd.schema import dump_toml
from edmd.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
DOCUMENTS = ("README.md", "docs/running.md")
CAP = {"--replicas": 3, "--taps": 3, "--trajectory-taps": 3, "--partitions": 2, "--beds": 2}


def bash_blocks(text: str) -> list[str]:
    return re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M)


def documented_commands(doc: str) -> list[list[str]]:
    """The tapsuite commands of ``doc``'s bash blocks, as argv lists (after `tapsuite`)."""
    out = []
    for block in bash_blocks((ROOT / doc).read_text(encoding="utf-8")):
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            command: list[str] = []
            for w in words + ["&&"]:
                if w != "&&":
                    command.append(w)
                    continue
                if command and Path(command[0]).name == "tapsuite":
                    out.append(command[1:])
                command = []
    return out


def tiny(name: str) -> str:
    """The shipped scene ``name`` with its structure kept and its sizes cut."""
    d = Scene.load(ROOT / "scenes" / name).to_dict()
    d["system"]["n_particles"] = 20
    d["preparation"].update(equilibration_collisions_per_particle=10, settle_time=5.0)
    d["settling"] = {"rule": "fixed"}
    d["tapping"].update(interval=5.0, taps=2)
    d["ensemble"]["replicas"] = 2
    if "trajectory" in d:
        d["trajectory"].update(taps=4, chunk_taps=4, burn_in=0)
    if "snapshots" in d:
        d["snapshots"].update(every=1, replicas=[r for r in d["snapshots"]["replicas"] if r < 2] or [0])
    text = dump_toml(d)
    Scene.loads(text, source=f"tiny {name}")  # still a valid scene
    return text


def scaled(argv: list[str], *, lammps: bool) -> list[str]:
    out = ["scenes/demo.toml" if a == "SCENE" else a for a in argv]
    for i, a in enumerate(out[:-1]):
        if a in CAP:
            out[i + 1] = str(min(int(out[i + 1]), CAP[a]))
    if out[0] == "demo":
        out += ["--scene", "scenes/demo.toml"] + ([] if lammps else ["--no-lammps"])
    return out


def heavy(argv: list[str]) -> bool:
    return (argv[0] in ("compare", "sweep", "demo") or argv[:2] in (["run", "lammps"], ["run", "liggghts"])
            or "--scheduler" in argv or "--partitions" in argv)


def output_of(argv: list[str]) -> str | None:
    for i, a in enumerate(argv[:-1]):
        if a in ("-o", "--output"):
            return argv[i + 1]
    return "demo_output" if argv[0] == "demo" else None


def uses_scheduler_file(doc: str) -> bool:
    return any("--scheduler-file" in argv for argv in documented_commands(doc))


def scheduler_file_cluster(path: Path, *, processes: bool = False, n_workers: int = 1):
    """A LocalCluster on loopback (free ports) whose scheduler writes ``path``."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=n_workers, processes=processes, threads_per_worker=1, protocol="tcp",
                        host="127.0.0.1", dashboard_address=":0", scheduler_kwargs={"scheduler_file": str(path)})


def run_documented(doc: str, workdir: Path, *, full: bool, scheduler: str | None = None,
                   scheduler_file: Path | None = None):
    (workdir / "scenes").mkdir()
    for name in ("demo.toml", "paper.toml"):
        (workdir / "scenes" / name).write_text(tiny(name))
    ran, skipped = [], []
    for argv in documented_commands(doc):
        if (heavy(argv) and not full) or (any("liggghts" in a for a in argv) and not shutil.which("liggghts")):
            skipped.append(argv)
            continue
        cmd = scaled(argv, lammps=full)
        if "--scheduler" in cmd:
            cmd[cmd.index("--scheduler") + 1] = scheduler
        if "--scheduler-file" in cmd:
            assert scheduler_file is not None, (doc, argv, "no cluster for --scheduler-file")
            cmd[cmd.index("--scheduler-file") + 1] = str(scheduler_file)
        out = output_of(cmd)
        if out and not {"--resume", "--force"} & set(cmd) and cmd[0] != "demo":
            p = workdir / out
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
        res = subprocess.run([sys.executable, "-m", "tapsuite", *cmd], cwd=workdir, env=ENV,
                             capture_output=True, text=True, timeout=1800 if full else 300)
        assert res.returncode == 0, (f"{doc}: `tapsuite {shlex.join(argv)}` (run as `tapsuite "
                                     f"{shlex.join(cmd)}`) exited {res.returncode}:\n{res.stderr[-3000:]}")
        assert "Traceback" not in res.stderr
        if out and cmd[0] not in ("verify", "scene"):
            assert (workdir / out).exists(), (doc, cmd, "wrote nothing")
        ran.append(cmd)
    return ran, skipped


def test_the_documents_hold_tapsuite_commands():
    readme, running = (documented_commands(d) for d in DOCUMENTS)
    assert ["run", "edmd", "scenes/demo.toml", "-o", "demo.h5", "--workers", "2"] in readme
    assert any(c[:2] == ["trajectory", "edmd"] for c in readme) and any(c[0] == "analyze" for c in readme)
    assert len(running) >= 15 and any(c[:2] == ["run", "lammps"] for c in running)


def test_scaling_keeps_the_command_and_caps_its_sizes():
    argv = ["run", "edmd", "scenes/paper.toml", "-o", "small.h5", "--replicas", "200", "--taps", "50"]
    assert scaled(argv, lammps=False) == argv[:6] + ["3", "--taps", "3"]
    settle = ["settle", "scenes/paper.toml", "-o", "s", "--beds", "64", "--warmup", "1"]
    assert scaled(settle, lammps=False) == settle[:5] + ["2", "--warmup", "1"]
    assert scaled(["demo"], lammps=False) == ["demo", "--scene", "scenes/demo.toml", "--no-lammps"]
    # the stand-in keeps the amplitudes the documented commands refer to
    demo = Scene.loads(tiny("demo.toml"))
    shipped = Scene.load(ROOT / "scenes" / "demo.toml")
    assert demo.tapping.amplitudes == shipped.tapping.amplitudes
    assert demo.trajectory_amplitudes() == shipped.trajectory_amplitudes()
    assert demo.lammps == shipped.lammps and demo.system.n_particles == 20


@pytest.mark.parametrize("doc", DOCUMENTS)
def test_documented_edmd_commands_run_as_written(doc, tmp_path):
    if uses_scheduler_file(doc):
        sf = tmp_path / "test-scheduler.json"
        with scheduler_file_cluster(sf):
            ran, skipped = run_documented(doc, tmp_path, full=False, scheduler_file=sf)
        assert any("--scheduler-file" in c for c in ran)
    else:
        ran, skipped = run_documented(doc, tmp_path, full=False)
    assert ran, doc
    assert all(heavy(c) for c in skipped)
    if doc == "README.md":  # the first run's report exists where the README says
        assert (tmp_path / "report" / "report.html").is_file()


@pytest.mark.slow
@pytest.mark.needs_lammps
@pytest.mark.parametrize("doc", DOCUMENTS)
def test_every_documented_command_runs_as_written(doc, tmp_path):
    """The LAMMPS, cluster, partition, compare and sweep lines too (minutes)."""
    sf = tmp_path / "test-scheduler.json"
    with scheduler_file_cluster(sf, processes=True, n_workers=2) as cluster:
        ran, skipped = run_documented(doc, tmp_path, full=True, scheduler=cluster.scheduler_address,
                                      scheduler_file=sf)
    assert all(any("liggghts" in a for a in c) for c in skipped) and ran  # LIGGGHTS only where installed
    assert (tmp_path / "demo_output" / "report" / "report.html").is_file()
