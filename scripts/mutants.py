#!/usr/bin/env python3
"""A small mutation driver for the code cargo-mutants does not reach: the geometry crate, the CLI
commands and the Python training code (docs/mutation-testing.md).

It makes the patch kinds a careless edit makes, one at a time, in this checkout: a binary operator
swapped (+ -, * /, < <=, > >=, == !=, && ||, and or), a sign dropped, an integer literal moved by
one, a float literal doubled. Each mutant runs the tier's tests in order, the cheapest first; the
first tier that fails catches it, and a mutant no tier fails is missed. A mutant that does not
build is unviable; one that runs past the time limit is caught by it (a loop made endless).

Usage: scripts/mutants.py geometry|cli|training [--sample N] [--seed S] [--in-diff REV]
                          [--file PATH] [--list]
Writes mutants.out/AREA/{caught,missed,unviable}.txt and prints the score. Do not edit or build
here while it runs: the mutants are written into this checkout, and each file is restored after.
"""

import argparse
import bisect
import dataclasses
import io
import pathlib
import random
import re
import signal
import subprocess
import sys
import time
import tokenize

ROOT = pathlib.Path(__file__).resolve().parents[1]
PYTEST = [str(ROOT / ".venv" / "bin" / "python"), "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider"]
RELEASE_CLI = ["cargo", "build", "--release", "--locked", "-q", "-p", "phasor-cli", "--bins"]


@dataclasses.dataclass(frozen=True)
class Area:
    files: tuple  # globs under ROOT
    tiers: tuple  # (name, [commands][, stems]): each command a list of arguments; stems, where
    # given, are the files (by stem) the tier is run for
    timeout: int  # seconds for one tier
    # a first tier of the tests named for the mutated file (its stem to test files), where they
    # are a small part of the tiers' tests
    own: dict = dataclasses.field(default_factory=dict)


def cargo_test(*packages, tests=()):
    return ["cargo", "test", "--release", "--locked", "-q", *(f"-p{p}" for p in packages), *tests]


# the training code's two halves: what makes a scene, and what trains on it
SCENES = ("augment", "camera", "indoor", "photo_scenes", "photos", "procedural", "render")
TRAINER = ("arguments", "datasets", "distributed", "files", "loading", "losses", "train", "__init__")

AREAS = {
    # the crate's own tests, then the CLI's (depth, rectify, infer's clouds), then the pytest files
    # that run those commands against OpenCV and by number
    "geometry": Area(
        files=("crates/geometry/src/**/*.rs",),
        tiers=(
            ("crate", [cargo_test("phasor-geometry")]),
            ("cli", [cargo_test("phasor-cli")]),
            ("pytest", [RELEASE_CLI, PYTEST + ["tests/python/test_depth.py", "tests/python/test_rectify.py"]]),
        ),
        timeout=900,
    ),
    "cli": Area(
        files=("crates/cli/src/**/*.rs",),
        tiers=(
            ("crate", [cargo_test("phasor-cli")]),
            (
                "pytest",
                [
                    RELEASE_CLI,
                    PYTEST
                    + [
                        "tests/python/test_depth.py",
                        "tests/python/test_rectify.py",
                        "tests/python/test_hostile_cli.py",
                        "tests/python/test_real_pairs.py",
                    ],
                ],
            ),
        ),
        timeout=1200,
    ),
    # the scene generators and the trainer, against their own test files
    "training": Area(
        files=("graphs/phasornet/python/phasornet/training/*.py",),
        tiers=(
            (
                "scenes",
                [
                    PYTEST
                    + [
                        "tests/python/test_augment.py",
                        "tests/python/test_photo_scenes.py",
                        "tests/python/test_indoor.py",
                        "tests/python/test_losses.py",
                    ]
                ],
                SCENES,
            ),
            ("trainer", [PYTEST + ["tests/python/test_train.py", "tests/python/test_distributed.py"]], TRAINER),
        ),
        timeout=900,
        own={
            "augment": ["tests/python/test_augment.py"],
            "camera": ["tests/python/test_indoor.py"],
            "indoor": ["tests/python/test_indoor.py"],
            "losses": ["tests/python/test_losses.py"],
            "photo_scenes": ["tests/python/test_photo_scenes.py"],
            "photos": ["tests/python/test_photo_scenes.py"],
            "render": ["tests/python/test_photo_scenes.py"],
        },
    ),
}

SWAPS = {
    "+": "-",
    "-": "+",
    "*": "/",
    "/": "*",
    "<": "<=",
    "<=": "<",
    ">": ">=",
    ">=": ">",
    "==": "!=",
    "!=": "==",
    "&&": "||",
    "||": "&&",
    "+=": "-=",
    "-=": "+=",
    "and": "or",
    "or": "and",
}


# names that come in pairs, where a slip writes one for the other: an axis, a side, a bound
PARTNERS = {}
for a, b in [
    ("fx", "fy"), ("cx", "cy"), ("sx", "sy"), ("x", "y"), ("dx", "dy"), ("width", "height"),
    ("w", "h"), ("left", "right"), ("min", "max"), ("lo", "hi"), ("near", "far"),
]:  # fmt: skip
    PARTNERS[a], PARTNERS[b] = b, a


@dataclasses.dataclass(frozen=True)
class Mutant:
    path: str
    line: int  # 1-based
    col: int  # 0-based, in the line
    old: str
    new: str

    def name(self):
        return f"{self.path}:{self.line}:{self.col + 1}: replace {self.old} with {self.new or '(nothing)'}"


def literal_mutation(text):
    """An integer moves by one (0 to 1, n to n+1); a float doubles (0.0 to 1.0)."""
    t = text.replace("_", "")
    suffix = re.search(r"(f32|f64|u8|u16|u32|u64|usize|i32|i64|isize)$", t)
    body, tail = (t[: suffix.start()], suffix.group()) if suffix else (t, "")
    if re.fullmatch(r"\d+", body):
        return str(int(body) + 1) + tail
    if re.fullmatch(r"(\d+\.\d*|\d*\.\d+)([eE][-+]?\d+)?|\d+[eE][-+]?\d+", body):
        v = float(body)
        return (repr(v * 2.0) if v != 0.0 else "1.0") + tail
    return None


def spaced(line, col, width):
    """rustfmt and ruff put one space either side of a binary operator, and none inside generics,
    references, derefs or unary minus: this tells the binary ones apart without a parser."""
    before = line[col - 1] if col > 0 else " "
    after = line[col + width] if col + width < len(line) else " "
    return before == " " and after in " \n"


def unary_minus(line, col):
    before = line[:col].rstrip()
    after = line[col + 1 : col + 2]
    return (not before or before[-1] in "(,[=:{" or before.endswith(("return", " -", " +"))) and (
        after.isalnum() or after in "(._"
    )


def python_mutants(path, text):
    out = []
    lines = text.splitlines(keepends=True)
    names = set(re.findall(r"\b\w+\b", text))
    tokens = tokenize.generate_tokens(io.StringIO(text).readline)
    for tok in tokens:
        (row, col), s = tok.start, tok.string
        if row > len(lines):
            break
        line = lines[row - 1]
        if tok.type == tokenize.OP and s in SWAPS and spaced(line, col, len(s)):
            out.append(Mutant(path, row, col, s, SWAPS[s]))
        elif tok.type == tokenize.OP and s == "-" and unary_minus(line, col):
            out.append(Mutant(path, row, col, "-", ""))
        elif tok.type == tokenize.NAME and s in ("and", "or"):
            out.append(Mutant(path, row, col, s, SWAPS[s]))
        elif tok.type == tokenize.NAME and s in PARTNERS and PARTNERS[s] in names:
            out.append(Mutant(path, row, col, s, PARTNERS[s]))
        elif tok.type == tokenize.NUMBER:
            new = literal_mutation(s)
            if new is not None:
                out.append(Mutant(path, row, col, s, new))
    return out


RUST_TOKEN = re.compile(
    r"""(?P<skip>//[^\n]*|/\*.*?\*/|r(?P<hashes>\#*)".*?"(?P=hashes)|b?"(?:\\.|[^"\\])*"|b?'(?:\\.|[^'\\])'|'[a-z_]+\b)
      |(?P<num>\b\d[\d_]*(?:\.\d[\d_]*)?(?:[eE][-+]?\d+)?(?:f32|f64|u8|u16|u32|u64|usize|i32|i64|isize)?\b)
      |(?P<op>&&|\|\||<=|>=|==|!=|\+=|-=|[-+*/<>])
      |(?P<name>\b[a-z_]\w*\b)""",
    re.S | re.X,
)


def rust_mutants(path, text):
    # the crate's unit tests are not mutated: they are what judges the mutants
    end = text.find("#[cfg(test)]")
    body = text if end < 0 else text[:end]
    starts = [0] + [m.end() for m in re.finditer("\n", text)]
    out = []
    names = set(re.findall(r"\b\w+\b", body))
    for m in RUST_TOKEN.finditer(body):
        s = m.group()
        if m.group("skip") or (m.group("name") and PARTNERS.get(s) not in names):
            continue
        pos = m.start()
        row = bisect.bisect_right(starts, pos) - 1
        line_end = text.find("\n", pos)
        line = text[starts[row] : line_end if line_end >= 0 else len(text)]
        col = pos - starts[row]
        if m.group("num"):
            # an index or a tuple field (`.0`) is not a literal worth moving
            if line[:col].endswith("."):
                continue
            new = literal_mutation(s)
            if new is not None:
                out.append(Mutant(path, row + 1, col, s, new))
        elif s in SWAPS and spaced(line, col, len(s)):
            out.append(Mutant(path, row + 1, col, s, SWAPS[s]))
        elif s == "-" and unary_minus(line, col):
            out.append(Mutant(path, row + 1, col, "-", ""))
        elif m.group("name"):
            out.append(Mutant(path, row + 1, col, s, PARTNERS[s]))
    return out


def changed_lines(rev, path):
    """The line numbers of `path` that differ from `rev` (added or changed)."""
    diff = subprocess.run(
        ["git", "diff", "-U0", rev, "--", path], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    lines = set()
    for m in re.finditer(r"^@@ -\S+ \+(\d+)(?:,(\d+))? @@", diff, re.M):
        start, count = int(m.group(1)), int(m.group(2) or 1)
        lines.update(range(start, start + count))
    return lines


def apply(text, m):
    lines = text.splitlines(keepends=True)
    line = lines[m.line - 1]
    assert line[m.col : m.col + len(m.old)] == m.old, m.name()
    lines[m.line - 1] = line[: m.col] + m.new + line[m.col + len(m.old) :]
    return "".join(lines)


def tiers_for(area, path, only=None):
    """The tiers that judge a mutant of `path`, in order: its own test file, then the area's."""
    stem = pathlib.Path(path).stem
    own = area.own.get(stem)
    tiers = [("own", [PYTEST + own])] if own else []
    tiers += [(t[0], t[1]) for t in area.tiers if len(t) < 3 or stem in t[2]]
    return [t for t in tiers if not only or t[0] in only]


def run_tiers(area, path, log, only=None):
    """The first tier whose tests fail, "timeout", "unviable" when the code does not build, or
    None when every tier passes."""
    for name, commands in tiers_for(area, path, only):
        for cmd in commands:
            try:
                r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=area.timeout)
            except subprocess.TimeoutExpired:
                return f"{name} (timeout)"
            if r.returncode != 0:
                out = r.stdout + r.stderr
                log.write(f"--- {' '.join(cmd[:6])}\n{out[-3000:]}\n")
                if cmd[0] == "cargo" and re.search(r"error(\[E\d+\])?: |could not compile", out):
                    if "test result: FAILED" not in out and "panicked" not in out:
                        return "unviable"
                if "SyntaxError" in out or "IndentationError" in out:
                    return "unviable"
                return name
    return None


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("area", choices=sorted(AREAS))
    p.add_argument("--sample", type=int, help="test N mutants drawn at random (seeded) instead of all")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--in-diff", metavar="REV", help="only lines changed since REV")
    p.add_argument("--file", action="append", help="only these files (paths under the root)")
    p.add_argument("--match", metavar="REGEX", help="only mutants whose name (as --list prints it) matches")
    p.add_argument("--tier", action="append", help="run only these tiers (own, then the area's by name)")
    p.add_argument("--no-baseline", action="store_true", help="skip the unmutated run of the tiers")
    p.add_argument("--list", action="store_true", help="print the mutants and stop")
    a = p.parse_args()
    area = AREAS[a.area]
    paths = sorted({f for g in area.files for f in ROOT.glob(g)})
    if a.file:
        wanted = {(ROOT / f).resolve() for f in a.file}
        paths = [f for f in paths if f.resolve() in wanted]
        if not paths:
            p.error(f"--file: none of {a.file} is in the {a.area} area ({', '.join(area.files)})")
    mutants = []
    for f in paths:
        rel = str(f.relative_to(ROOT))
        text = f.read_text()
        found = python_mutants(rel, text) if f.suffix == ".py" else rust_mutants(rel, text)
        if a.in_diff:
            keep = changed_lines(a.in_diff, rel)
            found = [m for m in found if m.line in keep]
        mutants += found
    if a.match:
        mutants = [m for m in mutants if re.search(a.match, m.name())]
    if a.sample is not None and a.sample < len(mutants):
        mutants = sorted(random.Random(a.seed).sample(mutants, a.sample), key=lambda m: (m.path, m.line, m.col))
    if a.list:
        for m in mutants:
            print(m.name())
        print(f"{len(mutants)} mutants", file=sys.stderr)
        return 0
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--", *[str(f) for f in paths]], cwd=ROOT, capture_output=True, text=True
    ).stdout
    if dirty.strip():
        p.error(f"commit or stash the changes to the {a.area} files first: the mutants are written into them")
    if not a.no_baseline:
        # the unmutated code must pass every tier it will be judged by, or every mutant would
        # count as caught (a missing binary, a path outside this checkout)
        commands = []
        for m in mutants:
            for name, cmds in tiers_for(area, m.path, a.tier):
                commands += [(name, c) for c in cmds if (name, c) not in commands]
        for name, cmd in commands:
            r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=area.timeout)
            if r.returncode != 0:
                print((r.stdout + r.stderr)[-3000:], file=sys.stderr)
                p.error(f"the {name} tier fails without a mutant ({' '.join(cmd[:8])}): fix that first")
        print(f"mutants: baseline: {len(commands)} test commands pass unmutated", flush=True)
    # a stopped run must still restore the file it mutated: SIGTERM unwinds like Ctrl-C
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    out = ROOT / "mutants.out" / a.area
    out.mkdir(parents=True, exist_ok=True)
    results = {"caught": [], "missed": [], "unviable": []}
    with open(out / "log.txt", "w") as log:
        for i, m in enumerate(mutants, 1):
            f = ROOT / m.path
            original = f.read_text()
            t0 = time.monotonic()
            try:
                f.write_text(apply(original, m))
                log.write(f"=== {m.name()}\n")
                verdict = run_tiers(area, m.path, log, a.tier)
            finally:
                f.write_text(original)
            kind = "unviable" if verdict == "unviable" else "missed" if verdict is None else "caught"
            results[kind].append(f"{m.name()}" + (f"  [{verdict}]" if kind == "caught" else ""))
            print(f"[{i}/{len(mutants)}] {kind:8} {time.monotonic() - t0:5.0f} s  {m.name()}", flush=True)
            for k, names in results.items():
                (out / f"{k}.txt").write_text("".join(n + "\n" for n in names))
    if any(cmd[0] == "cargo" for _, commands in area.tiers for cmd in commands):
        # the last mutant's binaries must not stay behind in target/release
        subprocess.run(RELEASE_CLI, cwd=ROOT, check=False)
    viable = len(results["caught"]) + len(results["missed"])
    score = f"{len(results['caught'])}/{viable}" if viable else "none viable"
    print(f"mutants: {a.area}: caught {score}, {len(results['unviable'])} unviable; missed: {out / 'missed.txt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
