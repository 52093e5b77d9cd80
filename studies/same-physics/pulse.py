"""Why soft spheres do not become EDMD's hard spheres in a bed: the tap's pulse through lasting contacts.

    python studies/same-physics/pulse.py                       # chains, then 5 beds x A = 4.5, 6, 8
    python studies/same-physics/pulse.py --part chain
    python studies/same-physics/pulse.py --part bed --replicas 0,1 --amplitudes 4.5
    python studies/same-physics/pulse.py --part scan

A DEM leg converges to an event-driven one as t_c -> 0 only where every collision is binary:
where the contact is over before the next one starts. A tap is not such a collision. The tapped
layer pushes into a bed whose spheres touch (the DEM bed at rest sits on static contacts; the
EDMD bed rattles with gaps of ~1e-5 a), and with Hertz contacts whose damping keeps e(u) fixed
along the series, ``eta_n0 ~ t_c^(-3/2)`` (docs/lammps.md, "One law, exactly"), the equations of
a group of spheres in contact with no preload are the same at every t_c once lengths are
measured in the overlap (u t_c) and time in t_c: their outcome does not depend on t_c at all.
Gravity's preload breaks that only by (preload / dynamic overlap) ~ t_c^(2/3), which vanishes as
t_c -> 0. So along the series the DEM tap tends to the multi-contact Hertz pulse, and EDMD's
sequence of binary collisions is a different limit (reached only when t_c is below the gaps'
crossing time, gap / u ~ 1e-6 here).

Two measurements:

* ``chain``: k spheres in a line, touching, gravity off; the first moves onto the others at u.
  The final velocities in LAMMPS at t_c = 1e-2, 3e-3, 1e-3 (each scene's contact, its timestep
  t_c / 20) and in EDMD under the calibrated table. k = 2 is the calibration itself (one binary
  collision); k >= 3 is the multi-contact pulse. EDMD also under the table with t_c = 1e-3.
* ``bed``: the study's prepared beds (replica seeds of ``tc1e-2.toml``), brought to rest in
  LAMMPS (kinetic energy below 1e-6 per sphere, at most 40 time units, no tap) at each t_c, then
  tapped once; EDMD taps the prepared bed itself, under the table and (``edmd recent``) under the
  table made elastic within t_c = 1e-3 of either sphere's last collision (Luding & McNamara's
  rule, ``[restitution] t_c``; the same prepared bed). V, the bulk volume and the energy are sampled
  every 0.05 time units for 1.5 A time units after the tap: the fraction of the tap's energy
  dissipated by t = 0.25, 1 and 1.5 A, and the largest rise of the bulk volume.

* ``scan``: the bed's tap in EDMD under the table made elastic within t_c = 1e-7 ... 1e-4
  (``SCAN_TC``), the same beds: the window at which the rule dissipates what the DEM tap does
  (``pulse/scan.json``; ``matched/`` runs the ensemble at that window).

Writes ``pulse/chain.json``, ``pulse/bed.json`` (every sample; each (t_c, replica, A) kept as it
finishes and skipped when rerun), ``pulse/summary.json`` and ``pulse/pulse.png``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from edmd import Restitution, Simulation
from edmd.ensemble import prepare_scene_bed
from edmd.scene import Scene, replica_seed
from validation.calibration import edmd_chain, lammps_chain
from validation.lammps_engine import LammpsReplica, export_bed
from validation.lammps_scene import lammps_setup

HERE = Path(__file__).resolve().parent
OUT = HERE / "pulse"
SCENES = {"1e-2": "tc1e-2.toml", "3e-3": "tc3e-3.toml", "1e-3": "tc1e-3.toml"}
CHAIN_K = (2, 3, 5, 8)
CHAIN_U = (1.0, 4.5, 8.0)
SAMPLE = 0.05          # time between bed samples, sqrt(a/g)
REST_KE = 1e-6         # per sphere: the DEM legs' settled bound
REST_CAP = 40.0
REST_CHECK = 0.5
RECENT_TC = 1e-3       # the Luding-McNamara window of the "edmd recent" variant (edmd-recent1e-3.toml)
SCAN_TC = (1e-7, 3e-7, 5e-7, 1e-6, 3e-6, 1e-5, 1e-4)   # the windows of the scan: which t_c dissipates what the DEM tap does


# ---------------------------------------------------------------- the chain ---------------
def run_chain() -> dict:
    base = Scene.load(HERE / SCENES["1e-2"])
    law = base.make_restitution()
    recent = _recent(law)
    out = {"k": list(CHAIN_K), "u": list(CHAIN_U), "edmd": {}, "edmd recent": {}, "lammps": {}}
    for k in CHAIN_K:
        for u in CHAIN_U:
            out["edmd"][f"{k} {u:g}"] = [float(x) for x in edmd_chain(law, k, u)]
            out["edmd recent"][f"{k} {u:g}"] = [float(x) for x in edmd_chain(recent, k, u)]
    for tc, name in SCENES.items():
        params = lammps_setup(Scene.load(HERE / name)).params
        out["lammps"][tc] = {f"{k} {u:g}": [float(x) for x in lammps_chain(params, k, u)] for k in CHAIN_K for u in CHAIN_U}
    return out


def chain_table(chain: dict) -> list[dict]:
    """Per (k, u): energy kept (sum v^2 / u^2) and the last sphere's v / u, each engine."""
    rows = []
    for key, ed in chain["edmd"].items():
        k, u = key.split()
        u = float(u)
        row = {"k": int(k), "u": u, "edmd": _chain_stats(ed, u)}
        if "edmd recent" in chain:
            row["edmd recent"] = _chain_stats(chain["edmd recent"][key], u)
        for tc, d in chain["lammps"].items():
            row[f"lammps {tc}"] = _chain_stats(d[key], u)
        rows.append(row)
    return rows


def _chain_stats(v, u: float) -> dict:
    v = np.asarray(v)
    return {"energy_kept": float(np.sum(v * v) / u ** 2), "last": float(v[-1] / u), "first": float(v[0] / u)}


# ---------------------------------------------------------------- the bed -----------------
def _sample(t: float, volume: float, bulk: float, kinetic: float, potential: float) -> list[float]:
    return [t, volume, bulk, kinetic, potential]


def _recent(law: Restitution, t_c: float = RECENT_TC) -> Restitution:
    """The study's table made elastic within t_c of either sphere's last collision."""
    return Restitution.from_mapping({**law.to_mapping(), "t_c": t_c})


def edmd_bed(scene: Scene, replica: int, amplitude: float, law: Restitution | None = None) -> list[list[float]]:
    """One tap of the prepared bed (prepared under the scene's law); ``law``: tap it under another."""
    sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, replica))
    if law is not None:
        sim = Simulation.from_state(sim.state(), box=(*sim.box[:2], None), wall=True, gravity=sim.gravity,
                                    restitution=law)
    rows = [_sample(-0.0, sim.volume, sim.bulk_volume, sim.kinetic_energy, sim.potential_energy)]
    sim.tap(amplitude, scene.tapping.bottom_layer_height)
    rows.append(_sample(0.0, sim.volume, sim.bulk_volume, sim.kinetic_energy, sim.potential_energy))
    for i in range(1, int(round(1.5 * amplitude / SAMPLE)) + 1):
        sim.advance(SAMPLE)
        rows.append(_sample(i * SAMPLE, sim.volume, sim.bulk_volume, sim.kinetic_energy, sim.potential_energy))
    return rows


def lammps_bed(scene: Scene, replica: int, amplitude: float) -> dict:
    setup = lammps_setup(scene)
    params = dataclasses.replace(setup.params, settle="interval")
    sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, replica))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        data = export_bed(sim, Path(d) / "bed.data")
        with LammpsReplica(params, restitution=setup.restitution, gravity=setup.gravity,
                           layer_height=setup.layer_height).load(data) as rep:
            def sample(t):
                x, v = rep.positions, rep.velocities
                vol, bulk, ke = rep.measure()
                return _sample(t, vol, bulk, ke, setup.gravity * float(x[:, 2].sum()))
            check = round(REST_CHECK / params.timestep)
            rest_time = 0.0
            while True:
                vol, bulk, ke = rep.measure()
                if ke / sim.n < REST_KE or rest_time >= REST_CAP - 1e-9:
                    break
                rep.advance_steps(check)
                rest_time += check * params.timestep
            rows.append(sample(-0.0))
            rep.kick(amplitude)
            rows.append(sample(0.0))
            steps = round(SAMPLE / params.timestep)
            for i in range(1, int(round(1.5 * amplitude / SAMPLE)) + 1):
                rep.advance_steps(steps)
                rows.append(sample(i * SAMPLE))
    return {"rest_time": rest_time, "rest_kinetic": float(ke / sim.n), "rows": rows}


def bed_stats(rows) -> dict:
    """Dissipated fraction of the tap's energy by t = 0.25, 1 and the end; the largest bulk rise."""
    r = np.asarray(rows)
    before, after = r[0], r[1]
    e = r[:, 3] + r[:, 4]
    injected = e[1] - e[0]
    t = r[:, 0]

    def dissipated(at):
        i = int(np.argmin(np.abs(t[1:] - at))) + 1
        return float((e[1] - e[i]) / injected)
    return {"injected": float(injected), "dissipated_0.25": dissipated(0.25), "dissipated_1": dissipated(1.0),
            "dissipated_end": dissipated(t[-1]), "bulk_rise": float(r[1:, 2].max() - before[2]),
            "bulk_rise_rel": float(r[1:, 2].max() / before[2] - 1.0)}


def run_bed(replicas, amplitudes, path: Path) -> dict:
    beds = json.loads(path.read_text()) if path.exists() else {}
    edmd_scene = Scene.load(HERE / SCENES["1e-2"])
    for a in amplitudes:
        for r in replicas:
            key = f"edmd A={a:g} replica={r}"
            if key not in beds:
                beds[key] = {"rows": edmd_bed(edmd_scene, r, a)}
                path.write_text(json.dumps(beds) + "\n")
            key = f"edmd recent A={a:g} replica={r}"
            if key not in beds:
                beds[key] = {"rows": edmd_bed(edmd_scene, r, a, _recent(edmd_scene.make_restitution()))}
                path.write_text(json.dumps(beds) + "\n")
            for tc, name in SCENES.items():
                key = f"lammps {tc} A={a:g} replica={r}"
                if key not in beds:
                    beds[key] = lammps_bed(Scene.load(HERE / name), r, a)
                    path.write_text(json.dumps(beds) + "\n")
                print(key, json.dumps(bed_stats(beds[key]["rows"])), flush=True)
    return beds


def run_scan(replicas, amplitudes, path: Path) -> dict:
    """EDMD taps of the prepared beds under the table made elastic within each t_c of SCAN_TC:
    the window at which the rule's tap dissipates what the DEM's does (``scan.json``)."""
    beds = json.loads(path.read_text()) if path.exists() else {}
    scene = Scene.load(HERE / SCENES["1e-2"])
    for a in amplitudes:
        for r in replicas:
            for tc in SCAN_TC:
                key = f"edmd t_c={tc:g} A={a:g} replica={r}"
                if key not in beds:
                    beds[key] = {"rows": edmd_bed(scene, r, a, _recent(scene.make_restitution(), tc))}
                    path.write_text(json.dumps(beds) + "\n")
                print(key, json.dumps(bed_stats(beds[key]["rows"])), flush=True)
    return beds


def summarise_beds(beds: dict) -> dict:
    """Per amplitude and engine: mean +- s.e. over replicas of each statistic, and the paired
    difference DEM - EDMD on the same replicas."""
    groups: dict = {}
    for key, val in beds.items():
        *engine, a, r = key.split()
        groups.setdefault(float(a[2:]), {}).setdefault(" ".join(engine), {})[int(r.split("=")[1])] = bed_stats(val["rows"])
    out = {}
    for a, by_engine in sorted(groups.items()):
        out[f"{a:g}"] = {}
        ref = by_engine.get("edmd", {})
        for engine, per in by_engine.items():
            stats = {}
            for name in next(iter(per.values())):
                x = np.array([per[r][name] for r in sorted(per)])
                stats[name] = _mean_se(x)
                if engine != "edmd":
                    common = sorted(set(per) & set(ref))
                    d = np.array([per[r][name] - ref[r][name] for r in common])
                    stats[name + " minus edmd"] = _mean_se(d)
            out[f"{a:g}"][engine] = {"replicas": len(per), **stats}
    return out


def _mean_se(x: np.ndarray) -> list[float]:
    return [float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else float("nan")]


def plot(chain: dict | None, beds: dict | None, path: Path, scan: dict | None = None) -> None:
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3 if scan else 2, figsize=(16.5 if scan else 11, 4.2), constrained_layout=True)
    ax = axes[0]
    if chain:
        rows = chain_table(chain)
        for u, marker in zip(CHAIN_U, "osd"):
            sel = [r for r in rows if r["u"] == u]
            ks = [r["k"] for r in sel]
            ax.plot(ks, [r["edmd"]["energy_kept"] for r in sel], marker + "-", color="black", ms=5,
                    label=f"EDMD, u = {u:g}")
            if "edmd recent" in sel[0]:
                ax.plot(ks, [r["edmd recent"]["energy_kept"] for r in sel], marker + ":", color="grey", ms=4,
                        label=f"EDMD, elastic within t_c = {RECENT_TC:g}" if u == CHAIN_U[0] else None)
            for tc, color in zip(SCENES, ("tab:blue", "tab:orange", "tab:green")):
                ax.plot(ks, [r[f"lammps {tc}"]["energy_kept"] for r in sel], marker, ms=9 - 2 * list(SCENES).index(tc),
                        mfc="none", color=color, label=f"LAMMPS t_c = {tc}" if u == CHAIN_U[0] else None)
        ax.set_xlabel("spheres in the touching chain, k  [1]")
        ax.set_ylabel(r"kinetic energy kept, $\sum v^2 / u^2$  [1]")
        ax.set_title("a touching chain struck at u (gravity off)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    ax = axes[1]
    if beds:
        for a, color in zip((4.5, 6.0, 8.0), ("tab:blue", "tab:orange", "tab:green")):
            for engine, ls in (("edmd", "-"), ("edmd recent", "-."), ("lammps 1e-2", ":"), ("lammps 1e-3", "--")):
                curves = [np.asarray(v["rows"]) for k, v in beds.items()
                          if " ".join(k.split()[:-2]) == engine and f"A={a:g} " in k]
                if not curves:
                    continue
                t = curves[0][1:, 0]
                frac = np.mean([(c[1, 3] + c[1, 4] - c[1:, 3] - c[1:, 4]) / (c[1, 3] + c[1, 4] - c[0, 3] - c[0, 4])
                                for c in curves], axis=0)
                ax.plot(t, frac, ls, color=color, label=f"A = {a:g}, {engine} ({len(curves)} beds)")
        ax.set_xscale("symlog", linthresh=0.1)
        ax.set_xlabel(r"time after the tap  [$\sqrt{a/g}$]")
        ax.set_ylabel("fraction of the tap's energy dissipated  [1]")
        ax.set_title(f"one tap of a bed at rest (N = 250), mean over beds, sampled every {SAMPLE:g}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6.5, ncol=1)
    if scan:
        ax = axes[2]
        for a, color in zip(("4.5", "6", "8"), ("tab:blue", "tab:orange", "tab:green")):
            per = scan.get(a, {})
            tcs = sorted(float(e.split("=")[1]) for e in per if e.startswith("edmd t_c="))
            if not tcs:
                continue
            m = np.array([per[f"edmd t_c={tc:g}"]["dissipated_0.25"] for tc in tcs])
            ax.errorbar(tcs, m[:, 0], m[:, 1], fmt="o-", color=color, ms=4, capsize=2,
                        label=f"A = {a}: EDMD, elastic within t_c")
            for engine, ls in (("edmd", "-"), ("lammps 1e-3", "--")):
                if engine in per:
                    y, e = per[engine]["dissipated_0.25"]
                    ax.axhspan(y - e, y + e, color=color, alpha=0.12)
                    ax.axhline(y, ls=ls, color=color, lw=1,
                               label=f"A = {a}: {'plain EDMD' if engine == 'edmd' else 'LAMMPS t_c = 1e-3'}")
        ax.set_xscale("log")
        ax.set_xlabel(r"window of the elastic repeat collision, t_c  [$\sqrt{a/g}$]")
        ax.set_ylabel("fraction of the tap's energy dissipated by t = 0.25  [1]")
        ax.set_title("EDMD's tap made elastic for repeat collisions within t_c (5 beds, mean ± s.e.)", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6.5, ncol=1)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("chain", "bed", "both", "scan"), default="both")
    ap.add_argument("--amplitudes", default="4.5,6,8")
    ap.add_argument("--replicas", default="0,1,2,3,4")
    args = ap.parse_args(argv)
    OUT.mkdir(exist_ok=True)
    chain_path, bed_path = OUT / "chain.json", OUT / "bed.json"
    if args.part in ("chain", "both") and not chain_path.exists():
        chain_path.write_text(json.dumps(run_chain(), indent=1) + "\n")
    if args.part in ("bed", "both"):
        run_bed([int(x) for x in args.replicas.split(",")], [float(x) for x in args.amplitudes.split(",")], bed_path)
    scan_path = OUT / "scan.json"
    if args.part == "scan":
        run_scan([int(x) for x in args.replicas.split(",")], [float(x) for x in args.amplitudes.split(",")], scan_path)
    chain = json.loads(chain_path.read_text()) if chain_path.exists() else None
    beds = json.loads(bed_path.read_text()) if bed_path.exists() else None
    scan = json.loads(scan_path.read_text()) if scan_path.exists() else None
    summary = {"chain": chain_table(chain) if chain else None, "bed": summarise_beds(beds) if beds else None,
               "scan": summarise_beds({**scan, **{k: v for k, v in beds.items() if k.startswith(("edmd A=", "lammps 1e-3 "))}})
               if scan and beds else None}
    (OUT / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    plot(chain, beds, OUT / "pulse.png", summary["scan"])
    if chain:
        for row in summary["chain"]:
            print("chain", json.dumps(row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
