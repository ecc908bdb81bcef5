"""The docs followed in order in one folder, as a new user does: README.md, then the
pages of docs/ in the order the README first names them (the others after, by name).

Every command of their shell blocks (```bash lines; ```console lines after ``$ ``)
runs, and no command writes a file an earlier one wrote, unless it says so
(``--overwrite``; a sweep of the same spec, which resumes; ``drumsweep refine``, which
adds runs to its input). The README's Python blocks run as one script after its
shell blocks. Not run: a block right under ``<!-- not a script: REASON -->`` and
the commands :func:`not_run` gives a reason for. The quick suite checks the names
(:func:`test_no_command_writes_an_earlier_commands_file`); the slow one runs it all.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys

import pytest
from test_readme import ROOT, _read, _written_files, python_blocks

from drumsweep.cli import build_parser
from drumsweep.cli.common import CLIError, check_output
from drumsweep.cli.plot import default_image
from drumsweep.cli.run import output as run_output
from drumsweep.cli.sweep import outputs as sweep_outputs
from drumsweep.orchestrator import load_spec

_SHELL = re.compile(r"^(?:[ \t]*<!-- not a script: ([^\n]*?) -->\n)?([ \t]*)```(bash|console)[ \t]*\n"
                    r"(.*?)^\2```[ \t]*$", re.DOTALL | re.MULTILINE)


def pages() -> list[str]:
    """README.md, then docs/*.md in the order the README first names them, then the rest."""
    named = re.findall(r"docs/(\w+\.md)", _read("README.md"))
    rest = sorted(n for n in os.listdir(os.path.join(ROOT, "docs")) if n.endswith(".md"))
    return ["README.md"] + [os.path.join("docs", n) for n in dict.fromkeys(named + rest)]


def shell_commands(text: str) -> list[tuple[int, str, str | None]]:
    """(line of the block's fence, command, why it is not run or None) of every command of
    the shell blocks of a Markdown text; ``a && b`` are two commands."""
    out = []
    for m in _SHELL.finditer(text):
        line, console = text.count("\n", 0, m.start(4)), m.group(3) == "console"
        lines = [s.strip() for s in m.group(4).splitlines()]
        k = 0
        while k < len(lines):
            cmd = lines[k]
            k += 1
            if console and not cmd.startswith("$ ") or not console and cmd.startswith("#"):
                continue  # output of the command before, or a comment
            cmd = cmd[2:] if console else cmd
            while cmd.endswith("\\") and k < len(lines):
                cmd, k = cmd[:-1].rstrip() + " " + lines[k], k + 1
            for part in cmd.split("&&"):
                out.append((line, part.strip(), m.group(1) or not_run(part.strip())))
    return out


def not_run(command: str) -> str | None:
    """Why the test does not run ``command`` (None: it does)."""
    words = shlex.split(command, comments=True)
    if words[:2] == ["pip", "install"]:
        return "installs: the test runs in the installed environment"
    if words[0] == "pytest":
        return "the test suite itself"
    if shutil.which(words[0], path=_path()) is None:
        return f"{words[0]} is not installed here"
    if "--cluster" in words and not {"--dry-run", "--print-job-script"} & set(words):
        return "submits batch jobs"
    return None


def _path() -> str:
    """PATH with this Python's scripts first (the installed ``drumsweep``)."""
    return os.pathsep.join([os.path.dirname(sys.executable), os.environ.get("PATH", "")])


def writes(command: str) -> list[tuple[str, str | None, bool]]:
    """The files a drumsweep command writes: (name, the sweep spec's hash for a sweep's
    file, whether it overwrites on purpose)."""
    words = shlex.split(command, comments=True)
    redirect = words.index(">") if ">" in words else None
    out = [(words[redirect + 1], None, True)] if redirect is not None else []
    if words[0] != "drumsweep":
        return out
    args = build_parser().parse_args(words[1:redirect])
    if args.command == "run":
        out.append((run_output(args), None, args.overwrite))
    elif args.command == "plot":
        out.append((args.output or default_image(args.input, args.figure), None,
                    args.overwrite))
    elif args.command == "sweep" and not (args.dry_run or args.print_job_script):
        spec = load_spec(None if args.spec is None else os.path.join(ROOT, args.spec))
        out += [(name, spec.hash, args.overwrite) for name in sweep_outputs(args, spec) if name]
    return out


def steps() -> list[tuple[str, int, str, str | None]]:
    """(page, line, command or Python script, why it is not run or None) in reading order;
    the README's Python blocks are one script (``python:`` in front) after its shell blocks."""
    out = []
    for page in pages():
        text = _read(page)
        out += [(page, line, cmd, why) for line, cmd, why in shell_commands(text)]
        if page == "README.md":
            script = "".join(code for _, code, reason in python_blocks(text) if not reason)
            out.append((page, python_blocks(text)[0][0], "python:" + script, None))
    return out


def collisions() -> list[str]:
    """Each command that would meet a file an earlier command wrote, and how."""
    written: dict[str, tuple[str, str | None]] = {}  # file -> (where, sweep spec hash)
    found = []
    for page, line, cmd, why in steps():
        if why:
            continue
        where = f"{page}:{line}"
        if cmd.startswith("python:"):
            made = [(name, None, False) for name in _written_files(cmd[7:])]
        else:
            made = writes(cmd)
        for name, spec_hash, overwrite in made:
            before = written.get(name)
            resumes = before is not None and spec_hash is not None and before[1] == spec_hash
            if before is not None and not overwrite and not resumes:
                found.append(f"{where} `{cmd[:60]}` writes {name}, written at {before[0]}")
            written[name] = (where, spec_hash)
    return found


def test_blocks_and_commands_are_found():
    text = ("```console\n$ drumsweep sweep a.toml --cluster slurm \\\n      --cores 2\nout\n```\n"
            "<!-- not a script: a transcript -->\n```bash\n# note\npip install . && pytest\n```\n")
    assert shell_commands(text) == [
        (1, "drumsweep sweep a.toml --cluster slurm --cores 2", "submits batch jobs"),
        (7, "pip install .", "a transcript"), (7, "pytest", "a transcript")]
    assert pages()[:3] == ["README.md", "docs/model.md", "docs/sweeps.md"]
    assert sorted(pages()) == sorted(["README.md"] + [f"docs/{n}" for n in os.listdir(
        os.path.join(ROOT, "docs")) if n.endswith(".md")])
    run = [s for s in steps() if not s[3]]
    assert len(run) >= 10 and any(s[2].startswith("python:") for s in run)


def test_what_commands_write():
    assert writes("drumsweep run --scene core -o run.nc") == [("run.nc", None, False)]
    assert writes("drumsweep run --scene pure") == [("pure.nc", None, False)]
    assert writes("drumsweep plot bed run.nc --overwrite") == [("run-bed.png", None, True)]
    default = load_spec(None).hash
    assert writes("drumsweep sweep") == [("drumsweep-regime.nc", default, False),
                                         ("drumsweep-regime.png", default, False)]
    assert writes("drumsweep sweep sweeps/regime_map.toml --dry-run") == []
    assert writes("drumsweep sweep --cluster slurm --cores 4 --memory 8GB --print-job-script "
                  "> job.sh") == [("job.sh", None, True)]


def test_no_command_writes_an_earlier_commands_file(tmp_path):
    assert collisions() == []
    # where one would, the refusal names the flag that overwrites
    (tmp_path / "a.png").write_bytes(b"")
    with pytest.raises(CLIError, match="pass --overwrite to replace it"):
        check_output(str(tmp_path / "a.png"), False)


@pytest.mark.slow
def test_every_command_runs_in_order_in_one_folder(tmp_path):
    os.symlink(os.path.join(ROOT, "sweeps"), tmp_path / "sweeps")
    env = dict(os.environ, MPLBACKEND="Agg", PATH=_path())
    for page, line, cmd, why in steps():
        if why:
            continue
        if cmd.startswith("python:"):
            (tmp_path / "readme.py").write_text(cmd[7:], encoding="utf-8")
            argv = [sys.executable, "readme.py"]
        else:
            argv = ["bash", "-c", cmd]
        res = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=3600, check=False)
        assert res.returncode == 0, f"{page}:{line} `{cmd[:200]}` failed:\n{res.stderr[-3000:]}"
    assert not list(tmp_path.glob("*.parts")), "a sweep's parts folder was left behind"
