"""The physics shared by the tiny scenes of the runner tests: cheap (the TC law settles a
20-sphere bed in a few hundred events) and real. Each test file adds its own sizes."""

TINY_PHYSICS = """\
[restitution]
law = "tc"
e = 0.5
t_c = 0.001
[preparation]
equilibration_collisions_per_particle = 10
settle_time = 5.0
[tapping]
amplitudes = [2.0, 4.0]
interval = 5.0
"""
