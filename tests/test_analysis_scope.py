"""analysis.scope: what a run is big enough to show, from its analysis summary."""
from analysis.scope import run_scope, scope_lines


def _summary(n, eps, I=0, erg=None, edwards=(), skipped=()):
    conv = {repr(a): {"I": I, "eps_star": eps, "n_replicas": n, "verdict": "converged"} for a in (1.0, 2.0)}
    return {"convergence": conv, "ergodicity": erg or {}, "edwards": list(edwards),
            "edwards_skipped": list(skipped), "settings": {"min_count": 20}}


def test_a_demo_sized_run_says_what_it_cannot_show_and_what_size_would():
    erg = {"2.0": {"outcome": "inconclusive: too few independent samples", "n_uncorrelated": 49,
                   "n_ensemble": 24, "n_ensemble_needed": 29}}
    scope = {s["figure"].split(" (")[0]: s for s in run_scope(_summary(24, 0.4705, erg=erg, skipped=[{"reason": "x"}]))}
    assert not any(s["shown"] for s in scope.values())
    # eps* ~ c sqrt(2/n): 0.4705 at n = 24 reaches 0.1 at n = 24 (0.4705/0.1)^2 = 532 (ceil)
    assert "532 replicas" in scope["Fig. 1"]["to_show"]
    assert "2126 replicas" in scope["Figs. 2-3"]["to_show"]  # eps* 0.05: 4x the replicas of 0.1, squared
    assert "29 replicas" in scope["Fig. 4"]["to_show"]
    assert "80 replicas" in scope["Fig. 5"]["to_show"]
    lines = scope_lines(run_scope(_summary(24, 0.4705, erg=erg, skipped=[{"reason": "x"}])))
    assert len(lines) == 4 and all("too small to show" in x and "to show it" in x for x in lines)


def test_a_run_with_power_is_said_to_show_its_figures():
    erg = {"7.5": {"outcome": "nonergodic", "n_uncorrelated": 1200, "n_ensemble": 2000}}
    scope = run_scope(_summary(2000, 0.0515, I=40, erg=erg, edwards=[{"amplitudes": [6.0, 7.5]}]))
    assert all(s["shown"] for s in scope), scope
    assert all("too small" not in x for x in scope_lines(scope))


def test_a_run_without_a_trajectory_says_so():
    scope = run_scope(_summary(600, 0.09, I=12))
    fig4 = next(s for s in scope if s["figure"].startswith("Fig. 4"))
    assert not fig4["shown"] and "no long trajectory" in fig4["finding"]
