"""Import circles in the crate, at two levels; prints 'none' or the circles, exit 1 on one.
`make lint` runs it: the layers of docs/architecture.md import one way.

- Modules: the crate's top-level modules (src/<m>.rs or src/<m>/), from `crate::x` paths in
  the code.
- Files: inside each module folder (src/<m>/, and nested ones such as src/sim/ext/), its files
  and sub-folders, from `super::x`, `self::x`, `crate::m::x` paths (`use` trees included) and,
  in the folder's own file, bare `x::` paths of its child modules. The folder's own file
  (`mod.rs`, or `ext.rs` for src/sim/ext/) is the module's face: it declares and re-exports
  its children, and they may use what it defines, so it is not a node; a name it re-exports
  counts as the child it comes from.

Unit-test modules (`#[cfg(test)] mod tests { ... }` to the end of a file) are left out; doc
links count (a doc link is an import for rustdoc)."""
import os
import re
import sys


def strip_tests(text):
    return re.sub(r"#\[cfg\(test\)\]\s*mod tests\s*\{.*", "", text, flags=re.S)


def sccs(edges):
    """The strongly connected components with more than one node (Tarjan)."""
    nodes = sorted(set(edges) | {w for v in edges for w in edges[v]})
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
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

    for v in nodes:
        if v not in index:
            visit(v)
    return out


def module_edges(src):
    """Top-level module -> the top-level modules its files name as `crate::x`."""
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
            for t in pat.findall(strip_tests(open(f).read())):
                if t in mods and t != m:
                    edges[m].add(t)
    return edges


def flatten(tree):
    """The paths of a `use` tree: `a::{b, c::{d, e as f}}` -> a::b, a::c::d, a::c::e."""
    tree = tree.strip()
    i = tree.find("{")
    if i < 0:
        return [tree.split(" as ")[0].strip()]
    prefix = tree[:i].rstrip(":").strip()
    parts, cur, depth = [], "", 0
    for ch in tree[i + 1 : tree.rfind("}")]:
        depth += (ch == "{") - (ch == "}")
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    out = []
    for p in (p.strip() for p in parts):
        if p:
            out += [prefix if q == "self" else prefix + "::" + q for q in flatten(p)]
    return out


USE = re.compile(r"\buse\s+([^;]*);")
PATH = re.compile(r"(?<![A-Za-z0-9_:])((?:crate|super|self)(?:::[A-Za-z_][A-Za-z0-9_]*)+)")


def file_edges(src):
    """Per module folder (as a path tuple): child -> the sibling children it names."""
    files = {}
    for dp, _, fs in os.walk(src):
        for f in fs:
            if f.endswith(".rs"):
                parts = os.path.relpath(os.path.join(dp, f), src)[:-3].split(os.sep)
                if parts[-1] == "mod":
                    parts = parts[:-1]
                files[os.path.join(dp, f)] = () if parts in (["lib"], ["main"]) else tuple(parts)
    mods = set(files.values())

    def children(m):
        return {x[-1] for x in mods if len(x) == len(m) + 1 and x[:-1] == m}

    texts = {p: strip_tests(open(p).read()) for p in files}
    # Names a folder's own file re-exports from its children: (folder, name) -> child.
    reexport = {}
    for p, m in files.items():
        for u in re.finditer(r"\bpub(?:\([a-z]+\))?\s+use\s+([^;]*);", texts[p]):
            for f in flatten(u.group(1)):
                segs = [s for s in f.split("::") if s != "self"]
                if len(segs) > 1 and segs[0] in children(m):
                    reexport[(m, segs[-1])] = segs[0]
    edges = {}
    for p, here in files.items():
        text = texts[p]
        own = children(here)  # non-empty only for a folder's own file
        named = [f for u in USE.finditer(text) for f in flatten(u.group(1))]
        named += PATH.findall(USE.sub("", text))
        named += ["self::" + c for c in own if re.search(r"(?<![A-Za-z0-9_:])" + c + "::", text)]
        for f in named:
            segs = f.split("::")
            if segs[0] == "crate":
                target = tuple(segs[1:])
            elif segs[0] == "self" or segs[0] in own:
                target = here + tuple(s for s in segs if s != "self")
            elif segs[0] == "super":
                base = here
                while segs and segs[0] == "super":
                    base, segs = base[:-1], segs[1:]
                target = base + tuple(segs)
            else:
                continue
            # Every folder (but the crate root, checked above) holding both names an edge.
            for d in range(1, len(here)):
                folder = here[:d]
                if target[:d] != folder or len(target) <= d:
                    break
                a = here[d]
                b = target[d] if folder + (target[d],) in mods else reexport.get((folder, target[d]))
                if b is not None and a != b:
                    edges.setdefault(folder, {}).setdefault(a, set()).add(b)
    return edges


src = sys.argv[1] if len(sys.argv) > 1 else "src"
circles = [",".join(c) for c in sccs(module_edges(src))]
for folder, edges in sorted(file_edges(src).items()):
    circles += ["/".join(folder) + "/{" + ",".join(c) + "}" for c in sccs(edges)]
print("; ".join(circles) if circles else "none")
sys.exit(1 if circles else 0)
