"""The balancer's checks of ``sojo validate`` (``nearshore.balance_sim``): a static uneven
cost field balanced within 5 % in 20 rounds, and a moving dam-break front kept under 15 %."""
from nearshore.balance_sim import (VALIDATE_COST, moving_front_study, run_balancer,
                                   uneven_static_scene)
from nearshore.slicegrid import SliceGrid


def validate_static_balance(layouts=((2, 2), (4, 1)), rounds: int = 20, halo: float = 0.5) -> dict:
    """The issue's check: on a static uneven cost field the time balancer reaches an
    imbalance below 5 % within ``rounds`` rounds; the count balancer's figure beside it."""
    scene = uneven_static_scene()
    n_i = scene.counts.sum(axis=1)
    out = {}
    for nx, ny in layouts:
        grid = SliceGrid.initial(nx, ny, scene.positions, halo, weights=n_i)
        t = run_balancer(grid.copy(), scene, VALIDATE_COST, "time", rounds)
        c = run_balancer(grid.copy(), scene, VALIDATE_COST, "count", rounds)
        first = next((k for k, v in enumerate(t["imbalance"]) if v < 0.05), None)
        key = f"{nx}x{ny}"
        out[key] = {"start": t["imbalance"][0], "time_balancer": t["imbalance"][-1],
                    "count_balancer": c["imbalance"][-1], "rounds_to_5_percent": first}
    return _worst_layout(out, "time_balancer", "count_balancer", 0.05)


def validate_moving_front(layouts=((4, 1), (2, 2)), rounds: int = 40) -> dict:
    """The issue's check: on a moving dam-break front the time balancer keeps the imbalance
    below 15 % (after the first quarter of the rounds); the count balancer's figure beside it."""
    out = {}
    for nx, ny in layouts:
        r = moving_front_study(nx, ny, rounds=rounds, verbose=False)
        out[f"{nx}x{ny}"] = {"time_balancer_max": r["time"]["max_after_warmup"],
                            "time_balancer_mean": r["time"]["mean"],
                            "count_balancer_max": r["count"]["max_after_warmup"],
                            "count_balancer_mean": r["count"]["mean"]}
    return _worst_layout(out, "time_balancer_max", "count_balancer_max", 0.15)


def _worst_layout(layouts: dict, time_key: str, count_key: str, tolerance: float) -> dict:
    """The check's result (cases.checks.result): the worst layout's time-balancer imbalance
    against ``tolerance``, each layout's time | count figures in the note, the layouts' own
    figures under ``layouts``."""
    error = max(v[time_key] for v in layouts.values())
    note = "imbalance per layout, time | count balancer: " + "; ".join(
        f"{k} {v[time_key]:.3g} | {v[count_key]:.3g}" for k, v in layouts.items())
    return {"error": float(error), "tolerance": tolerance, "passed": bool(error < tolerance),
            "note": note, "layouts": layouts}
