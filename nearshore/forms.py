"""The codes of EISPH's discrete forms, as the numba kernels take them (one place, so the
solver, the pressure solve and the wall-force probe read the same table).

``FREE_SURFACE_FORMS``: ``EISPHParams.free_surface`` -> (flag in the density pass, mode of
the pressure sweep, pressure-gradient form in the corrector). ``WALL_PRESSURE_FORMS``:
``EISPHParams.wall_pressure`` -> the wall extrapolation's mode. ``GRADIENT_FORMS``:
``EISPHParams.pressure_gradient`` -> the corrector's gradient form.
"""
FREE_SURFACE_FORMS = {"mirror": (1, 2, 4), "virtual": (1, 1, 3), "dirichlet": (2, 0, 1),
                      "surface_mirror": (1, 3, 7)}
WALL_PRESSURE_FORMS = {"kinematic": 0}     # the rejected variants: docs/eisph_findings.md
GRADIENT_FORMS = {"corrected": 0, "symmetric": 1, "difference": 2, "virtual": 3,
                  "symmetric_rho0": 4}
