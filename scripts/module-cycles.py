#!/usr/bin/env python3
"""Fails if, at any depth of any crate of the workspace, a module depends on a sibling that
depends back on it, directly or through others.

The module tree is followed from each crate root (src/lib.rs, src/main.rs, src/bin/*.rs) through
its `mod NAME;` declarations. A dependency is a `crate::`, `super::` or `self::` path (in a `use`
or in code) or a `use CHILD::...` of a child module, resolved to the module that defines the
item: a name a module only re-exports (`pub use child::Item`, `pub use child::*`) is followed to
where it is defined. A dependency of `a::b::c` on `a::d::e` is one of `a::b` on `a::d`: the
check is between the children of their nearest common module. A module may use its ancestors and
its descendants freely. Code after a module's `#[cfg(test)] mod tests` is left out, the tests of
a module being free to use what they test it with.

Prints every edge with --verbose; `--root DIR` checks another tree; `--self-test` checks the
check on two small crates it writes: a circle through `super::` and a re-export (as the one that
was in core's protocol module) must be found, the same modules without it must pass."""
import pathlib
import re
import sys

args = sys.argv[1:]
if "--self-test" in args:
    import subprocess
    import tempfile

    def check(files):
        with tempfile.TemporaryDirectory() as d:
            for path, text in {"Cargo.toml": "[package]\nname = \"t\"\n", **files}.items():
                (pathlib.Path(d) / path).parent.mkdir(parents=True, exist_ok=True)
                (pathlib.Path(d) / path).write_text(text)
            run = subprocess.run([sys.executable, __file__, "--root", d], capture_output=True, text=True)
            return run.returncode, run.stderr

    crate = {
        "src/lib.rs": "pub mod protocol;\n",
        "src/protocol/mod.rs": "pub mod intake;\npub mod streaming;\npub use streaming::Streamed;\n",
        "src/protocol/intake.rs": "use super::Streamed;\npub fn check(_: Streamed) {}\n",
        "src/protocol/streaming.rs": "use super::intake;\npub struct Streamed;\npub fn f() { intake::check(Streamed) }\n",
    }
    code, err = check(crate)
    assert code == 1 and "protocol::intake -> protocol::streaming -> protocol::intake" in err, (code, err)
    crate["src/protocol/streaming.rs"] = "pub struct Streamed;\n"
    code, err = check(crate)
    assert code == 0, (code, err)
    print("module-cycles: the self-test finds a circle through super:: and a re-export, and passes without it")
    sys.exit(0)
verbose = "--verbose" in args
root = pathlib.Path(args[args.index("--root") + 1]) if "--root" in args else pathlib.Path(__file__).resolve().parent.parent

IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
MOD_DECL = re.compile(r"((?:#\[[^\]]*\]\s*)*)(?:pub(?:\([^)]*\))?\s+)?mod\s+(" + IDENT + r")\s*;")
ITEM = re.compile(
    r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:const\s+fn|async\s+fn|unsafe\s+fn|fn|struct|enum|union|trait|type|const|static|macro_rules!)\s+("
    + IDENT + ")",
    re.M,
)
USE = re.compile(r"\b(pub(?:\([^)]*\))?\s+)?use\s+([^;]*);", re.S)
PATH = re.compile(r"(?<![A-Za-z0-9_:])(crate|super|self)((?:\s*::\s*" + IDENT + r")+)")


def strip(text):
    """The module's own code: comments, strings and its test module left out."""
    text = text.split("#[cfg(test)]\nmod tests")[0]
    text = re.sub(r"//[^\n]*", "", text)
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r'"(?:\\.|[^"\\])*"', '""', text)


def use_paths(tree):
    """The paths of a use tree (`a::{b, c::{d, e}}` -> a::b, a::c::d, a::c::e), each a list of
    segments; `self` in braces names the prefix itself; `as` renames are dropped."""
    tree = re.sub(r"\s+", "", tree)

    def expand(prefix, t):
        if "{" not in t:
            segs = [s for s in t.split("::") if s]
            segs = [s.split("as")[0] if re.fullmatch(IDENT + "as" + IDENT, s) else s for s in segs]
            if segs == ["self"]:
                return [prefix]
            return [prefix + segs]
        head, rest = t.split("{", 1)
        inner = rest[: rest.rfind("}")]
        head_segs = [s for s in head.split("::") if s]
        out, depth, start = [], 0, 0
        for i, ch in enumerate(inner + ","):
            if ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
            elif ch == "," and depth == 0:
                part = inner[start:i]
                if part:
                    out += expand(prefix + head_segs, part)
                start = i + 1
        return out

    return expand([], tree)


class Crate:
    def __init__(self, name, src):
        self.name, self.src = name, src
        self.files = {}  # module path (tuple) -> stripped text
        self.children = {}  # module path -> set of child names
        roots = [src / "lib.rs", src / "main.rs"] + sorted((src / "bin").glob("*.rs"))
        for i, f in enumerate(r for r in roots if r.exists()):
            # Each root is its own tree; the library's is the crate's `crate::`.
            base = () if f.name == "lib.rs" else (f"<{f.stem}>",)
            self.load(f, base, f.parent)

    def load(self, f, path, dir_):
        text = f.read_text()
        self.files[path] = strip(text)
        self.children.setdefault(path, set())
        for attrs, name in MOD_DECL.findall(self.files[path]):
            if "cfg(test)" in attrs:
                continue
            for cand in (dir_ / f"{name}.rs", dir_ / name / "mod.rs"):
                if cand.exists():
                    self.children[path].add(name)
                    self.load(cand, path + (name,), dir_ / name)
                    break

    def root_of(self, m):
        return m[:1] if m and m[0].startswith("<") else ()

    def is_module(self, m):
        return m in self.files

    def items(self, m):
        return set(ITEM.findall(self.files[m]))

    def reexports(self, m):
        """name -> the path its `pub use` points at, and the paths of glob re-exports."""
        named, globs = {}, []
        for vis, tree in USE.findall(self.files[m]):
            if not vis:
                continue
            for p in use_paths(tree):
                if p and p[-1] == "*":
                    globs.append(p[:-1])
                elif p:
                    named[p[-1]] = p
        return named, globs

    def absolute(self, m, segs):
        """The path `segs`, written in module `m`, from its tree's root; None if it leaves the
        crate (an outside crate or the standard library)."""
        if not segs:
            return None
        cur = list(m)
        if segs[0] == "crate":
            cur, segs = list(self.root_of(m)), segs[1:]
        elif segs[0] in ("self", "super"):
            while segs and segs[0] in ("self", "super"):
                if segs[0] == "super":
                    if len(cur) == len(self.root_of(m)):
                        return None
                    cur.pop()
                segs = segs[1:]
        elif segs[0] not in self.children.get(m, ()):
            return None
        return tuple(cur), segs

    def resolve(self, m, segs, seen=()):
        """The module that defines what `segs`, written in `m`, names."""
        start = self.absolute(m, segs)
        if start is None:
            return None
        cur, rest = start
        while rest and self.is_module(cur + (rest[0],)):
            cur, rest = cur + (rest[0],), rest[1:]
        if not rest or (cur, rest[0]) in seen:
            return cur
        seen = seen + ((cur, rest[0]),)
        if rest[0] in self.items(cur):
            return cur
        named, globs = self.reexports(cur)
        if rest[0] in named:
            target = self.resolve(cur, named[rest[0]], seen)
            return target if target is not None else cur
        for g in globs:
            target = self.resolve(cur, g + [rest[0]], seen)
            if target is not None and target != cur and rest[0] in self.items(target) | set(self.reexports(target)[0]):
                return target
        return cur

    def edges(self):
        """(from, to) between siblings: each dependency lifted to the children of the nearest
        common module of its two ends."""
        out = set()
        for m, text in self.files.items():
            paths = [p for _, tree in USE.findall(text) for p in use_paths(tree)]
            code = USE.sub("", text)
            paths += [[head] + re.sub(r"\s", "", tail).split("::")[1:] for head, tail in PATH.findall(code)]
            for p in paths:
                t = self.resolve(m, [s for s in p if s != "*"])
                if t is None:
                    continue
                k = 0
                while k < min(len(m), len(t)) and m[k] == t[k]:
                    k += 1
                if k < len(m) and k < len(t):
                    out.add((m[: k + 1], t[: k + 1]))
        return out


def crates():
    for toml in sorted(root.rglob("Cargo.toml")):
        if any(part in ("target", ".git") or part.startswith(".") for part in toml.relative_to(root).parts[:-1]):
            continue
        src = toml.parent / "src"
        if src.is_dir():
            yield Crate(str(toml.parent.relative_to(root)) or root.name, src)


def show(m):
    return "::".join(m) or "crate"


failed = False
for crate in crates():
    graph = {}
    for a, b in sorted(crate.edges()):
        graph.setdefault(a, []).append(b)
    if verbose:
        print(f"{crate.name}: " + "; ".join(f"{show(a)} -> {', '.join(show(b) for b in bs)}" for a, bs in sorted(graph.items())))
    state = {}

    def visit(m, path):
        global failed
        state[m] = "open"
        for d in graph.get(m, []):
            if state.get(d) == "open":
                cycle = path[path.index(d):] + [d]
                print(f"{crate.name}: import cycle {' -> '.join(map(show, cycle))}", file=sys.stderr)
                failed = True
            elif d not in state:
                visit(d, path + [d])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
sys.exit(1 if failed else 0)
