"""Scripted API session: skip, undo, go_on, finish, grow, in memory and in a folder."""

import json
import sys
import tempfile

import numpy as np

from prefnav import PreferenceSession, SessionConfig, SoftmaxUser, run_simulated, synthetic_set

out = {}
ts = (
    synthetic_set(24, 5, seed=3)
    if "seed" in synthetic_set.__code__.co_varnames
    else synthetic_set(24, 5, rng=np.random.default_rng(3))
)
s = PreferenceSession.in_memory(ts, SessionConfig(n_queries=12, seed=4, stop_at=0.7, n_samples=300))
w = np.array([0.5, -0.3, 0.6, 0.2, 0.1])
w /= np.linalg.norm(w)
log = []
for i in range(30):
    q = s.ask()
    if q is None:
        if s.stopped_because == "target" and not s.continued:
            s.go_on()
            log.append(("go_on", s.n_answered))
            continue
        break
    if i == 2:
        s.skip(q.id)
        log.append(("skip", q))
        continue
    if i == 4:
        s.tell(q.id, 1)
        s.undo()
        log.append(("undo", q))
        continue
    a = 1 if (ts.phi[q.a] - ts.phi[q.b]) @ w * s.scaling.scale.mean() >= 0 else -1
    s.tell(q.id, a)
    log.append(("tell", q, a))
    if s.continued and s.n_answered >= 9:
        s.finish()
        log.append(("finish",))
        break
est = s.estimate()
out["mem"] = {
    "log": [list(map(str, l)) for l in log],
    "mean": est.mean.tolist(),
    "ecos": est.expected_cosine,
    "stop": s.stopped_because,
    "w": s.weights_json()["w_raw"],
}
d = tempfile.mkdtemp()
s2 = PreferenceSession.create(d + "/st", ts, SessionConfig(n_queries=6, seed=5, n_samples=300))
run_simulated(s2, SoftmaxUser(w), seed=1)
grown = (
    synthetic_set(6, 5, seed=9)
    if "seed" in synthetic_set.__code__.co_varnames
    else synthetic_set(6, 5, rng=np.random.default_rng(9))
)
s2.grow(grown, budget=10, min_answers=2)
run_simulated(s2, SoftmaxUser(w), seed=2)
s2.close()
s3 = PreferenceSession.open(d + "/st")
e3 = s3.estimate()
out["grown"] = {
    "answers": [[q.id, q.a, q.b, a] for q, a in s3.answers],
    "mean": e3.mean.tolist(),
    "stop": s3.stopped_because,
    "wj": {k: v for k, v in s3.weights_json().items() if k not in ("diagnostics",)},
}
json.dump(out, open(sys.argv[1], "w"), indent=1, sort_keys=True, default=str)
