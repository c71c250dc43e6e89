"""sojo's scenes and pipeline: scene files, the stages that drive offshore, nearshore and
coupling, the reports, the checks of ``sojo validate`` and the CLI. Its public names load on
first use."""

import lazy_loader as _lazy

# the public names and the modules they live in, imported when first asked for (SPEC 1)
__getattr__, __dir__, __all__ = _lazy.attach(__name__, submod_attrs={
    "bundled": ["bundled_scenes"],
    "handover_site": ["handover_site"],
    "pipeline": ["run_scene"],
    "planner": ["make_plan"],
    "scene": ["Scene", "load_scene", "parse_scene"],
})
