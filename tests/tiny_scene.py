"""The physics shared by the tiny scenes of the runner tests: cheap (a few thousand events per
tap) and real. Each test file adds its own sizes. The runner mechanics are tested on the
fixed-interval rule, which makes every tap the same length; a bed of 20 spheres is one
layer, a near-elastic 2-d gas that takes tens of time units to sleep, so the sleep rule is
tested on deeper beds (tests/test_settling.py)."""

TINY_PHYSICS = """\
[restitution]
law = "tc"
e = 0.5
t_c = 0.001
[preparation]
equilibration_collisions_per_particle = 10
settle_time = 5.0
[settling]
rule = "fixed"
[tapping]
amplitudes = [2.0, 4.0]
interval = 5.0
"""


def cli_scene(name: str) -> str:
    """The tiny scene of the CLI tests: 20 spheres, 2 replicas x 3 taps, a 4-tap trajectory."""
    return (f'name = "{name}"\n[system]\nn_particles = 20\nphi_initial = 0.2\n' + TINY_PHYSICS
            + "taps = 3\n[ensemble]\nreplicas = 2\nseed = 5\n[trajectory]\ntaps = 4\nchunk_taps = 4\n")


def ar1(rng, shape, phi):
    """Unit-variance AR(1) series along the last axis (synthetic correlated taps)."""
    import numpy as np

    z = np.empty(shape)
    z[..., 0] = rng.normal(size=shape[:-1])
    for t in range(1, shape[-1]):
        z[..., t] = phi * z[..., t - 1] + np.sqrt(1 - phi * phi) * rng.normal(size=shape[:-1])
    return z
