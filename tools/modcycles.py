"""Import circles among the crate's top-level modules (src/<m>.rs or src/<m>/), from `crate::x`
paths in the code (unit-test modules excluded). Prints 'none' or the circles; exit 1 on one.
`make lint` runs it: the layers of docs/architecture.md import one way."""
import os
import re
import sys

src = sys.argv[1] if len(sys.argv) > 1 else "src"
mods = {}
for name in os.listdir(src):
    p = os.path.join(src, name)
    if name in ("main.rs", "lib.rs") or name.startswith("."):
        continue
    if name.endswith(".rs"):
        mods[name[:-3]] = [p]
    elif os.path.isdir(p):
        mods[name] = [os.path.join(dp, f) for dp, _, fs in os.walk(p) for f in fs if f.endswith(".rs")]
edges = {m: set() for m in mods}
pat = re.compile(r"crate::([a-z_][a-z0-9_]*)")
for m, files in mods.items():
    for f in files:
        text = open(f).read()
        text = re.sub(r"#\[cfg\(test\)\]\s*mod tests\s*\{.*", "", text, flags=re.S)
        for t in pat.findall(text):
            if t in mods and t != m:
                edges[m].add(t)
index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]


def visit(v):
    index[v] = low[v] = counter[0]
    counter[0] += 1
    stack.append(v)
    on.add(v)
    for w in sorted(edges[v]):
        if w not in index:
            visit(w)
            low[v] = min(low[v], low[w])
        elif w in on:
            low[v] = min(low[v], index[w])
    if low[v] == index[v]:
        comp = []
        while True:
            w = stack.pop()
            on.discard(w)
            comp.append(w)
            if w == v:
                break
        if len(comp) > 1:
            out.append(sorted(comp))


sys.setrecursionlimit(10000)
for v in sorted(edges):
    if v not in index:
        visit(v)
print("; ".join(",".join(c) for c in out) if out else "none")
sys.exit(1 if out else 0)
