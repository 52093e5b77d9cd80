"""The verdicts table of studies/reproduction/README.md, from the committed stores and reports.

    tapsuite analyze studies/reproduction/n250.h5 -o studies/reproduction/report-n250 --force --common-replicas --replica-burn-in 125 --fig1-amplitude 3.0
    python studies/reproduction/claims.py            # writes claims-n250.md/.json, updates README

Each store's claims are judged by analysis.claims on its report's summary.json and its
volumes; N = 250 maps the paper's amplitudes by A' = 0.50 A (README, Design; 0.80 A until 2026-12-18), N = 1000 is
the paper's own. The README's table between its two markers is replaced; nothing else.
"""
from __future__ import annotations

import json
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10 (pyproject: tomli there)
    import tomli as tomllib

import numpy as np

from analysis.claims import claims_markdown, finite_size_markdown, judge
from analysis.io import load_volumes
from analysis.store import open_results

HERE = Path(__file__).resolve().parent
RUNS = {"n250": 0.50, "n1000": 1.0}
BEGIN, END = "<!-- claims:begin -->", "<!-- claims:end -->"


def main() -> None:
    blocks, judged, setups = [], {}, {}
    for name, factor in RUNS.items():
        store, summary = HERE / f"{name}.h5", HERE / f"report-{name}" / "summary.json"
        if not (store.exists() and summary.exists()):
            blocks.append(f"**{name}**: no store or report yet.")
            continue
        s = json.loads(summary.read_text())
        # the measure the report judged, and its replicas: the README's analyze commands pass
        # --common-replicas, so the claims read the same replicas (claim 1's narrowing among them)
        data = load_volumes(store, measure=s.get("measure", "volume"), common_replicas=True)
        for a, e in data.ensembles.items():
            n, have = s["convergence"].get(repr(float(a)), {}).get("n_replicas"), int(np.isfinite(e).all(axis=1).sum())
            if n is None:
                raise SystemExit(f"claims.py: {summary} has no convergence result at A = {a:g} (the store has "
                                 f"{have} complete replicas there; the report's notes say why it was skipped)")
            if n != have:
                raise SystemExit(f"claims.py: {summary} judged {n} replicas at A = {a:g}, the store's common "
                                 f"replicas are {have}: regenerate the report with the README's "
                                 f"`tapsuite analyze ... --common-replicas` command first")
        claims = judge(s, data.ensembles, amplitude_factor=factor)
        label = f"N = {s['n_particles']}"
        judged[label] = claims
        scene = tomllib.loads(open_results(store).scene_text)
        setups[label] = {**scene, "amplitude factor": factor,
                         "replicas judged": sorted({int(v["n_replicas"]) for v in s["convergence"].values()}),
                         "replica test burn-in (--replica-burn-in)": s["settings"].get("replica_burn_in")}
        table = claims_markdown(claims)
        (HERE / f"claims-{name}.md").write_text(table + "\n")
        (HERE / f"claims-{name}.json").write_text(json.dumps([c.to_dict() for c in claims], indent=1) + "\n")
        done = {float(k): v["n_replicas"] for k, v in s["convergence"].items()}
        blocks.append(f"**{name}** (amplitude factor {factor:g}; replicas used per amplitude: "
                      + ", ".join(f"{a:g}: {n}" for a, n in sorted(done.items())) + ")\n\n" + table)
    if len(judged) > 1:  # finite size as a result: the claims side by side, with every setup difference
        table = finite_size_markdown(judged, setups)
        (HERE / "claims-finite-size.md").write_text(table + "\n")
        blocks.append("**Finite size** (each run's verdict, claim by claim)\n\n" + table)
    readme = HERE / "README.md"
    text = readme.read_text()
    i, j = text.index(BEGIN) + len(BEGIN), text.index(END)
    readme.write_text(text[:i] + "\n" + "\n\n".join(blocks) + "\n" + text[j:])
    print("\n\n".join(blocks))


if __name__ == "__main__":
    main()
