"""sojo: nearshore package."""
import os

# OpenMP threads that wait by sleeping, not spinning: with another process on one of the
# cores, spinning threads took the cycles the descheduled thread needed and a 2-thread run
# fell to a third of its 1-thread speed (benchmarks/bench_pipeline.py --busy); idle, it costs
# 0-8 %. Read when numba starts its threads; a user's own setting is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
