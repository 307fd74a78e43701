"""A synthetic study over a large pool, timed: the first query, per-answer ask / tell CPU, peak RSS, reopening and
`prefnav check`.

    OMP_NUM_THREADS=1 .venv/bin/python scripts/large_pool_study.py N ANSWERS RUN_DIR   (RUN_DIR must not exist)
"""

import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.trajectory import synthetic_set

n, budget, run = int(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
ts = synthetic_set(n, 6, np.random.default_rng(0))
t0, c0 = time.perf_counter(), time.process_time()
s = PreferenceSession.create(run, ts, SessionConfig(n_queries=budget, seed=0))
create_s = time.perf_counter() - t0
q = s.ask()
first_s, first_cpu_s = time.perf_counter() - t0, time.process_time() - c0
user = SoftmaxUser(s.person_weights(unit(np.random.default_rng(1).standard_normal(6))))
ask_ms, tell_ms, select_ms, update_ms = [], [], [], []
while q is not None:
    c = time.process_time()
    s.tell(q.id, int(user.answer(s._phi_scaled[q.a] - s._phi_scaled[q.b], np.random.default_rng([0, 11, q.id]))))
    tell_ms.append(1e3 * (time.process_time() - c))
    update_ms.append(1e3 * s.last_update_cpu_s)
    c = time.process_time()
    q = s.ask()
    if q is not None:
        ask_ms.append(1e3 * (time.process_time() - c))
        select_ms.append(1e3 * s.last_select_cpu_s)
s.write_weights()
s.close()
peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
t = time.perf_counter()
PreferenceSession.open(run).close()
open_s = time.perf_counter() - t
t = time.perf_counter()
check = subprocess.run([sys.executable, "-m", "prefnav.cli", "check", str(run)], capture_output=True, text=True)
check_s = time.perf_counter() - t


def med(v):
    return round(statistics.median(v[1:]), 1)  # the first of each is the compile


print(json.dumps({"n": n, "answers": budget, "create_s": round(create_s, 2), "first_query_s": round(first_s, 2),
                  "first_query_cpu_s": round(first_cpu_s, 2), "ask_cpu_ms": med(ask_ms),
                  "select_cpu_ms": med(select_ms), "tell_cpu_ms": med(tell_ms), "update_cpu_ms": med(update_ms),
                  "peak_rss_gb": round(peak_gb, 2), "open_s": round(open_s, 2), "check_s": round(check_s, 2),
                  "check_exit": check.returncode}))
