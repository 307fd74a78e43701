"""The house's size: classes over 300 lines, functions over 80, imports inside functions (-v lists prefnav's own)."""

import ast
import sys
from pathlib import Path

root = Path(sys.argv[1] if len(sys.argv) > 1 else "src/prefnav")
classes, funcs, fl_own, fl_all = [], [], [], 0
files_with = set()
for p in sorted(root.rglob("*.py")):
    tree = ast.parse(p.read_text())
    top = set(id(n) for n in tree.body)
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            classes.append((node.end_lineno - node.lineno + 1, f"{p}:{node.name}"))
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            funcs.append((node.end_lineno - node.lineno + 1, f"{p}:{node.name}"))
            for sub in ast.walk(node):
                if isinstance(sub, ast.Import | ast.ImportFrom):
                    fl_all += 1
                    files_with.add(str(p))
                    mod = sub.module if isinstance(sub, ast.ImportFrom) else sub.names[0].name
                    if (isinstance(sub, ast.ImportFrom) and sub.level) or (mod or "").startswith("prefnav"):
                        fl_own.append(f"{p}:{sub.lineno}:{mod}")
classes.sort(reverse=True)
funcs.sort(reverse=True)
print("classes >300:", [c for c in classes if c[0] > 300][:10], "max", classes[0])
print("functions >80:", len([f for f in funcs if f[0] > 80]), [f for f in funcs if f[0] > 80][:15])
print("function-level imports:", fl_all, "in", len(files_with), "files; of prefnav's own:", len(fl_own))
if "-v" in sys.argv:
    print("\n".join(fl_own))
