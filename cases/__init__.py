"""sojo's scenes and pipeline: scene files, the stages that drive offshore, nearshore and
coupling, the reports, the checks of ``sojo validate`` and the CLI. Its public names load on
first use."""

_API = {
    "Scene": "scene",
    "bundled_scenes": "bundled",
    "load_scene": "scene",
    "make_plan": "planner",
    "parse_scene": "scene",
    "run_scene": "pipeline",
}
__all__ = sorted(_API)


def __getattr__(name):
    """The public names, imported from their modules when first asked for (PEP 562)."""
    if name in _API:
        import importlib
        return getattr(importlib.import_module(f"{__name__}.{_API[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API))
