"""Compare two output trees of scripts/same_outputs/run.sh, leaving out volatile fields (times, CPU seconds, paths)."""

import csv
import io
import json
import re
import sys
from pathlib import Path

import numpy as np

A, B = Path(sys.argv[1]), Path(sys.argv[2])
VOL = re.compile(
    r"(^time$|timestamp|cpu|wall|elapsed|per_s$|_at$|^date$|started|duration|response_time|decision_s|fps|^created)",
    re.I,
)
ROOTS = sorted([str(A), str(B)], key=len, reverse=True)


def norm(o):
    if isinstance(o, str):
        for r in ROOTS:
            o = o.replace(r, "ROOT")
        return o
    if isinstance(o, dict):
        return {k: norm(v) for k, v in o.items() if not VOL.search(k)}
    if isinstance(o, list):
        return [norm(v) for v in o]
    return o


def load(p):
    s = p.suffix
    if s == ".json":
        return norm(json.loads(p.read_text()))
    if s == ".jsonl":
        return [norm(json.loads(l)) for l in p.read_text().splitlines() if l.strip()]
    if s == ".npz":
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k].tobytes() + str(z[k].dtype).encode() + str(z[k].shape).encode() for k in z.files}
    if s == ".csv":
        rows = list(csv.DictReader(io.StringIO(p.read_text())))
        return [norm(r) for r in rows]
    return None


diff = same = skipped = 0
fa = {p.relative_to(A) for p in A.rglob("*") if p.is_file() and p.name not in (".lock", "log.txt", "token")}
fb = {p.relative_to(B) for p in B.rglob("*") if p.is_file() and p.name not in (".lock", "log.txt", "token")}
for r in sorted(fa ^ fb):
    print("ONLY in", "A" if r in fa else "B", r)
    diff += 1
for r in sorted(fa & fb):
    pa, pb = A / r, B / r
    try:
        la, lb = load(pa), load(pb)
    except Exception as exc:
        print("ERR", r, exc)
        diff += 1
        continue
    if la is None:
        if pa.read_bytes() == pb.read_bytes():
            same += 1
        else:
            skipped += 1
            print("bytes differ (not compared)", r) if "-v" in sys.argv else None
        continue
    if la == lb:
        same += 1
    else:
        diff += 1
        print("DIFF", r)
        if isinstance(la, dict) and isinstance(lb, dict):
            ks = [k for k in set(la) | set(lb) if la.get(k) != lb.get(k)]
            print("   keys:", ks[:12])
        elif isinstance(la, list) and isinstance(lb, list):
            print(
                "   lens",
                len(la),
                len(lb),
                "first diff",
                next((i for i, (x, y) in enumerate(zip(la, lb, strict=False)) if x != y), None),
            )
            i = next((i for i, (x, y) in enumerate(zip(la, lb, strict=False)) if x != y), None)
            if i is not None and isinstance(la[i], dict):
                print(
                    "   ",
                    {k: (la[i].get(k), lb[i].get(k)) for k in set(la[i]) | set(lb[i]) if la[i].get(k) != lb[i].get(k)},
                )
print(f"same {same}, differ {diff}, unparsed-bytes-differ {skipped}")
