"""Every command line the book and the README print for a reader to copy (`python -m is_core ...`,
`python -m is_core.book ...`, `python -m is_core.bench ...`) is one the code accepts: the arguments parse, the experiments and
profiles of a sweep exist, and the notebook parameters of a driver call are declared (the
driver's own validation, without executing anything)."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([*ROOT.glob("book/*.md"), *ROOT.glob("book/experiments/*.md"), ROOT / "README.md"])
#: a line that shows a command's shape rather than one to run ("train ... --log", "<folder>", "[--profile ci|book]")
PLACEHOLDER = re.compile(r"\.\.\.|<[a-z ]+>|\[--|\|")


def _commands():
    found = []
    for page in PAGES:
        text = page.read_text()
        blocks = re.findall(r"```(?:bash|sh|console)?\n(.*?)```", text, flags=re.S)
        lines = [ln for b in blocks for ln in b.replace("\\\n", " ").splitlines()]
        lines += re.findall(r"`(python -m is_core[^`]*)`", re.sub(r"```.*?```", "", text, flags=re.S))
        for line in lines:
            line = line.split(" #")[0].strip()
            if re.match(r"python -m is_core(\.book|\.bench)?( |$)", line) and not PLACEHOLDER.search(line):
                found.append((page.relative_to(ROOT).as_posix(), line))
    return sorted(set(found))


COMMANDS = _commands()


def test_the_pages_print_commands_to_check():
    assert len(COMMANDS) >= 20 and any(c.startswith("python -m is_core.book ") for _, c in COMMANDS)
    assert any(c.startswith("python -m is_core sweep ") for _, c in COMMANDS)


@pytest.mark.parametrize("page, line", COMMANDS, ids=[f"{p}: {c}" for p, c in COMMANDS])
def test_every_printed_command_is_accepted(page, line):
    argv = shlex.split(line)[3:]
    if line.startswith("python -m is_core.bench"):
        from is_core import bench

        args = bench.build_parser().parse_args(argv)
        assert args.device in ("cpu", "cuda"), f"{page}: {line!r}"
        return
    if line.startswith("python -m is_core.book"):
        from is_core import book

        args = book.build_parser().parse_args(argv)
        if not args.list:
            book.plan(args.profile, args.only, [tuple(kv) for kv in args.parameter])
        return
    from is_core import sweep
    from is_core.__main__ import build_parser

    if not argv:  # the bare command, named in prose
        return
    if argv[0] in ("sweep", "merge") and len(argv) == 1:
        return  # "python -m is_core sweep" (or merge) named in prose, not a call
    if "--help" in argv:
        with pytest.raises(SystemExit) as done:
            build_parser().parse_args(argv)
        assert done.value.code == 0
        return
    args = build_parser().parse_args(argv)
    if args.command == "sweep" and not args.list:
        assert args.names, f"{page}: {line!r} names no experiment"
        sweep.jobs(args.names, args.profile, args.results)
