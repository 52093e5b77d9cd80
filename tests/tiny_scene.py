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


#: The soft-sphere engines' tiny physics: a threshold law whose e is the constant e LAMMPS and
#: LIGGGHTS use (``[lammps] restitution``), and a stiff Hertz contact (t_c = 1e-2).
SOFT_RESTITUTION = '[restitution]\nlaw = "threshold"\ne = 0.8\nu_c = 0.05\n'
SOFT_CONTACT = "[lammps]\ncontact_time = 1e-2\nrestitution = 0.8\n"


def soft_scene(*, n_particles: int = 30, amplitudes=(2.0, 3.0), interval: float = 3.0, taps: int = 2,
               replicas: int = 2, seed: int = 99, settle_time: float | None = 10.0, lammps: str = "",
               tables: str = "") -> str:
    """A tiny scene that EDMD, LAMMPS and LIGGGHTS all run, on the fixed-interval rule (the
    defaults: 30 spheres, A = 2 and 3, 2 replicas x 2 taps). ``lammps``: more ``[lammps]`` keys
    (lines); ``tables``: more tables, after ``[lammps]``."""
    prep = "" if settle_time is None else f"[preparation]\nsettle_time = {settle_time!r}\n"
    return (f"[system]\nn_particles = {n_particles}\nphi_initial = 0.2\n{SOFT_RESTITUTION}{prep}"
            f'[settling]\nrule = "fixed"\n[tapping]\namplitudes = {[float(a) for a in amplitudes]}\n'
            f"interval = {float(interval)!r}\ntaps = {taps}\n[ensemble]\nreplicas = {replicas}\nseed = {seed}\n"
            + SOFT_CONTACT + (lammps.strip() + "\n" if lammps.strip() else "") + tables)


def ar1(rng, shape, phi):
    """Unit-variance AR(1) series along the last axis (synthetic correlated taps)."""
    import numpy as np

    z = np.empty(shape)
    z[..., 0] = rng.normal(size=shape[:-1])
    for t in range(1, shape[-1]):
        z[..., t] = phi * z[..., t - 1] + np.sqrt(1 - phi * phi) * rng.normal(size=shape[:-1])
    return z
