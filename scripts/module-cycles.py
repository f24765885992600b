#!/usr/bin/env python3
"""Fails if a module of any workspace crate imports a module that imports it back, directly or
through others. A module is a top-level file (or folder) of a crate's src/; an edge is any
`crate::NAME` in its files (`use` or a path) before its `#[cfg(test)]` module, the tests of a
module being free to use what they test it with. Prints each crate's edges with --verbose."""
import pathlib
import re
import sys

root = pathlib.Path(__file__).resolve().parent.parent
verbose = "--verbose" in sys.argv
failed = False
for src in sorted(root.glob("*/src")):
    modules = {}
    for f in src.rglob("*.rs"):
        rel = f.relative_to(src)
        top = rel.parts[0][:-3] if len(rel.parts) == 1 else rel.parts[0]
        if top in ("lib", "main"):
            continue
        text = f.read_text().split("#[cfg(test)]\nmod tests")[0]
        deps = set(re.findall(r"\bcrate::([a-z_][a-z0-9_]*)", text))
        modules.setdefault(top, set()).update(d for d in deps if d != top)
    names = set(modules)
    graph = {m: sorted(d for d in deps if d in names) for m, deps in modules.items()}
    if verbose:
        print(f"{src.parent.name}: " + "; ".join(f"{m} -> {', '.join(d) or '-'}" for m, d in sorted(graph.items())))
    state = {}

    def visit(m, path):
        global failed
        state[m] = "open"
        for d in graph[m]:
            if state.get(d) == "open":
                cycle = path[path.index(d):] + [d]
                print(f"{src.parent.name}: import cycle {' -> '.join(cycle)}", file=sys.stderr)
                failed = True
            elif d not in state:
                visit(d, path + [d])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
sys.exit(1 if failed else 0)
