"""Every `spl …` command the README and docs/ show still parses and resolves its configuration,
as `spl config` would (nothing is computed): a documented command that no longer parses fails CI.

Commands are read from the fenced shell blocks of README.md and docs/*.md: continuation lines
joined, `for VAR in A B; do … $VAR … done` loops expanded, leading `VAR=value` assignments and
trailing comments dropped. A `--root` is pointed at a fixture NCLT folder."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from spl.app import cli
from spl.app.ablate import parse_vary, variant_config
from spl.config import parse_set_flags

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL = ("", "bash", "sh", "shell", "console")
LOOP = re.compile(r"^for (\w+) in ([^;]+); do\s*$")


def shell_blocks(text: str) -> list[str]:
    """The text of every fenced block whose language is a shell's (or none)."""
    blocks, language, lines = [], None, []
    for line in text.splitlines():
        fence = re.match(r"^\s*```\s*(\S*)", line)
        if fence and language is None:
            language, lines = fence.group(1), []
        elif fence:
            if language in SHELL:
                blocks.append("\n".join(lines) + "\n")
            language = None
        elif language is not None:
            lines.append(line)
    return blocks


def shell_lines(block: str) -> list[str]:
    """The block's commands: continuations joined, loops expanded."""
    joined = re.sub(r"\\\n\s*", " ", block)
    lines, out, i = joined.splitlines(), [], 0
    while i < len(lines):
        loop = LOOP.match(lines[i].strip())
        if loop:
            name, values = loop.group(1), loop.group(2).split()
            body = []
            i += 1
            while i < len(lines) and lines[i].strip() != "done":
                body.append(lines[i])
                i += 1
            out += [line.replace(f"${name}", value) for value in values for line in body]
        else:
            out.append(lines[i])
        i += 1
    return out


def spl_argv(line: str) -> list[str] | None:
    """The arguments of an `spl` call on a shell line (None if it calls no `spl`)."""
    try:
        words = shlex.split(line, comments=True)
    except ValueError:
        return None
    while words and re.match(r"^[A-Za-z_][A-Za-z0-9_]*=", words[0]):
        words = words[1:]  # PYTHONPATH=... spl ...
    if not words or not (words[0] == "spl" or words[0].endswith("/bin/spl")):
        return None
    argv = words[1:]
    for stop in ("|", "&&", ";", ">", "2>&1"):
        if stop in argv:
            argv = argv[: argv.index(stop)]
    return argv


def documented_commands() -> list[tuple[str, list[str]]]:
    found = []
    for document in DOCUMENTS:
        for block in shell_blocks(document.read_text()):
            for line in shell_lines(block):
                argv = spl_argv(line)
                if argv is not None:
                    found.append((f"{document.name}: spl {' '.join(argv)}", argv))
    return found


COMMANDS = documented_commands()


def test_the_documents_show_commands_and_the_reader_finds_every_kind():
    verbs = {argv[0] for _, argv in COMMANDS if argv}
    assert {"config", "synth", "decode", "reproduce", "ablate", "doctor", "report", "evaluate"} <= verbs
    assert len(COMMANDS) >= 30
    assert any("extra_descriptors" in where for where, _ in COMMANDS)  # docs/descriptors.md's
    text = "x\n```python\nspl = 1\n```\n```bash\nspl config\n```\n```\nspl report runs/a\n```\n"
    assert shell_blocks(text) == ["spl config\n", "spl report runs/a\n"]
    # the reader itself: a loop, a continuation, an assignment and a comment
    block = "for v in a b; do\n  X=1 .venv/bin/spl $v --profile quick \\\n   --set seed=1  # why\ndone\necho spl\n"
    assert [spl_argv(line) for line in shell_lines(block)] == [
        ["a", "--profile", "quick", "--set", "seed=1"],
        ["b", "--profile", "quick", "--set", "seed=1"],
        None,
    ]


@pytest.mark.parametrize("where, argv", COMMANDS, ids=[where for where, _ in COMMANDS])
def test_a_documented_command_parses_and_resolves(where, argv, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # configs/ paths are relative to the repository
    args = cli.build_parser().parse_args(argv)
    if getattr(args, "root", None) is not None:
        fixture = tmp_path / "nclt"
        fixture.mkdir()
        args.root = str(fixture)
    if hasattr(args, "config_file"):  # every verb that resolves a study configuration
        config = cli._resolve(args)
        config.validate()
        if args.command == "ablate":
            overrides = parse_set_flags(args.sets)
            for flag in args.vary:
                key, values = parse_vary(flag)
                for value in values:
                    variant_config(config, key, value, args.config_file, overrides).validate()
    elif args.command == "doctor":
        parse_set_flags(args.sets)
