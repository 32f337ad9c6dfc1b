"""Every command line shown in README.md and docs/*.md is accepted by the real parser and, where it can run here, runs.

The project rule: the docs cannot drift from the CLI. A command line is a line of a fenced shell block (```,
```sh, ```bash, ```console) that starts with `rhhi`, `.venv/bin/rhhi` or `./run`, a trailing `# comment`
stripped and indented continuation lines joined; each becomes two tests, with the id FILE:LINE:

* test_parses: its argv (shlex-split, the `rhhi` prefix removed) is accepted by `rhhi.cli.build_parser()` as a
  complete command; a usage synopsis (`[--flag ...]` brackets) instead names an existing subcommand and only its
  flags; `./run X` is listed by `./run help`; a `rhhi daq ctl` request is one the control protocol accepts; the
  learners and `--param`s of `rhhi evaluate` build.
* test_runs: it really runs, in a subprocess in the test's working directory, and exits 0 — with at most the
  substitutions in EXECUTED (each says why) — unless PARSE_ONLY lists it, with the reason. A documented command
  that is neither executed nor listed there fails, so the docs cannot grow an unchecked command.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
SHELL_FENCES = frozenset({"", "sh", "bash", "shell", "console"})  # ```python, ```toml, ```json are not command lines
PREFIXES = ("rhhi", ".venv/bin/rhhi", "./run")
TIMEOUT_S = 300.0
# the installed console script (`.venv/bin/rhhi` in the docs), or the same entry point through -m
_SCRIPT = Path(sys.executable).with_name("rhhi")
RHHI = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "rhhi"]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


class Run(NamedTuple):
    """What the test runs for a documented command ({tmp}: the test's working directory), and why it differs."""

    text: str
    why: str = ""


DAQ_RUN = "rhhi daq run --simulate --duration 60 --speed 2 --sensor-rate 100 --out recordings"
DAQ_STATUS = "rhhi daq ctl status"
# The executed commands, keyed by the command as documented (prefix written `rhhi`). Every command runs with the
# test's working directory as its cwd, so relative outputs (recordings, cohort/, lab.toml, fixed.mcap) land there
# as documented; only the changes below are made.
EXECUTED: dict[str, Run] = {
    "rhhi config show": Run("rhhi config show"),
    "rhhi config show --commented": Run("rhhi config show --commented"),
    "rhhi config init --out lab.toml": Run("rhhi config init --out lab.toml"),
    "rhhi config check --config lab.toml": Run("rhhi config check --config lab.toml"),  # the file init wrote
    "rhhi config show --config lab.toml": Run("rhhi config show --config lab.toml"),
    "rhhi calibrate sensors --simulate": Run("rhhi calibrate sensors --simulate"),
    "rhhi calibrate bias --simulate --variation V1 --out /tmp/calibration.toml": Run(
        "rhhi calibrate bias --simulate --variation V1 --out {tmp}/calibration.toml",
        "--out into the test's directory, not the machine's shared /tmp",
    ),
    "rhhi calibrate gravity --simulate --non-interactive --out /tmp/calibration.toml": Run(
        "rhhi calibrate gravity --simulate --non-interactive --out {tmp}/calibration.toml",
        "--out into the test's directory, not the machine's shared /tmp",
    ),
    DAQ_RUN: Run(
        "rhhi daq run --simulate --duration 16 --speed 2 --sensor-rate 100 --out recordings --socket {tmp}/ctl.sock",
        "the same code path, ~4x shorter: 16 s still hold every step of the 60 s (session.start, a bias capture, "
        "a trial with its task-point marks, trial.stop, session.stop; the first trial ends ~14.5 s in), only the "
        "later trials are left out; --socket: not the user's default socket another daemon may hold",
    ),
    DAQ_STATUS: Run(
        "rhhi daq ctl --socket {tmp}/ctl.sock status",
        "'in another terminal, while it runs': while the simulated session above runs, on its socket",
    ),
    "rhhi sim cohort --pairs 14 --out cohort/": Run(
        "rhhi sim cohort --pairs 1 --out cohort/",
        "the same code path for one pair: ~17 s a pair (three tasks) here, 14 pairs would take ~4 min",
    ),
    "rhhi recover killed.mcap fixed.mcap": Run(
        "rhhi recover killed.mcap fixed.mcap",
        "killed.mcap: the session recorded above, cut at two thirds of its bytes as a killed recorder leaves it",
    ),
}
# Run first (once), because the command reads what they write.
PREREQUISITES: dict[str, tuple[str, ...]] = {
    "rhhi config show --config lab.toml": ("rhhi config init --out lab.toml",),
    "rhhi config check --config lab.toml": ("rhhi config init --out lab.toml",),
    "rhhi recover killed.mcap fixed.mcap": (DAQ_RUN,),
}
# What the output must be besides exit status 0 (re.search on stdout).
EXPECT_STDOUT: dict[str, str] = {
    "rhhi config check --config lab.toml": r"\Aok\n\Z",  # the documented "ok" (exit 0)
    "rhhi calibrate mvn recordings/SESSION.mcap --config lab.toml": r"(?m)^wrote MVN signs and offsets",
    DAQ_RUN: r"(?m)^session recorded: \S+\.mcap$",
}
# The operator's examples (`rhhi daq ctl CMD ...` without --config or --socket, other than status: a block of them
# is one operator's sequence) run in their documented order against one fresh daemon per block: the real
# `rhhi daq run` (not --simulate: no script of its own to compete with the operator's) with the simulated lab's
# devices in its process, its timeline never started so the wearer holds still. Substitution: `--socket` that
# daemon's, as docs/daemon.md says ("with the same --config or --socket").
OPERATOR_DAEMON = """
import dataclasses, sys
from pathlib import Path
from daq import clock
from daq.config import config_to_toml, load_config
from hw_sim.lab import SimulatedLab
from rhhi.cli import main

socket_path, out = sys.argv[1:3]
config = load_config(None)
config = dataclasses.replace(config, sensors=tuple(dataclasses.replace(s, output_rate_hz=100) for s in config.sensors))
lab = SimulatedLab(config)
Path("sim-lab.toml").write_text(config_to_toml(lab.start()))  # the devices' CAN channel, ptys and MVN port
try:
    with clock.installed(lab.clock.monotonic_ns, lab.clock.sleep, lab.clock.speed):
        status = main(["daq", "run", "--config", "sim-lab.toml", "--socket", socket_path, "--out", out])
finally:
    lab.stop()
sys.exit(status)
"""

# Documented commands that are only parse-checked here: id -> (the command there, why). The command is repeated so
# that a line that moved is reported as such (test_parse_only_names_documented_commands says where it went),
# never silently paired with another line's reason.
LAB = "needs the lab: lab.toml names its real CAN bus and the trackers' serial ports"
LAB_DAEMON = "talks to the lab daemon (`rhhi daq run --config lab.toml`); its request is checked against the protocol"
READDRESS = LAB + "; --readdress rewrites a new sensor's CAN IDs, the sensor alone on the bus"
POSES = LAB + "; a person turns the cuffs to each prompted pose"
PARSE_ONLY: dict[str, tuple[str, str]] = {
    "README.md:30": (
        "./run demo",
        "the whole job (2-3 min, and a first-time set-up); tests/test_demo.py runs its `rhhi demo --quick`",
    ),
    "README.md:42": ("./run test", "the test suite itself"),
    "README.md:88": ("rhhi calibrate sensors --config lab.toml --readdress 0x64 0xF0 0xF1 0xF2", READDRESS),
    "README.md:96": ("rhhi calibrate gravity --config lab.toml", POSES),
    "docs/daemon.md:44": ("rhhi daq run --config lab.toml --calibration calibration.toml --out /data/sessions", LAB),
    "docs/evaluation.md:4": (
        "rhhi evaluate SESSIONS_DIR --out REPORT_DIR [--learners tpgmm,lut] [--workers N] [--dask ADDRESS] "
        "[--seed S] [--pairs 1,2,...] [--param LEARNER.KEY=VALUE ...] [--conditioning trial] [--sensitivity] "
        "[--sensitivity-k bic,3,6] [--no-progress]",
        "a usage synopsis: its subcommand and every flag it names are checked",
    ),
    "docs/simulation.md:14": (
        "rhhi dataset cohort/pair01_P1_reach_cup.mcap --out dataset/ --csv",
        "needs a cohort session (~1 min to write); tests/learners/test_one_road.py runs `rhhi dataset` on a "
        "cohort written by the CLI and checks the files",
    ),
    "docs/evaluation.md:15": (
        "rhhi evaluate cohort/ --out report/ --workers 2 --param tpgmm.n_components=3",
        "125 s measured on the 1-pair cohort (144 fits; 55 s even with one task), over this file's budget; its "
        "learners and --param are built here, and tests/learners/test_report.py runs `rhhi evaluate` end to end",
    ),
}

# Documented usage the CLI refuses today: a fragment of the command -> (the bug, what its failure says, a workaround
# (regex, replacement) so an operator sequence can go on). Strict: such a command xfails while it fails with that
# message and FAILS once it works (then drop the entry).
KNOWN_BUGS: dict[str, tuple[str, str, tuple[str, str]]] = {
    # documented command fragment -> (why it fails, the failure it gives, a (pattern, repl) workaround for
    # the later commands of its sequence); each xfails only while it fails so, and fails the test once it works
}
SLOW = {  # executed commands that take seconds (measured on the shared 2-core host)
    DAQ_RUN: "14 s",
    DAQ_STATUS: "runs during DAQ_RUN",
    "rhhi recover killed.mcap fixed.mcap": "needs DAQ_RUN's recording",
    "rhhi calibrate bias --simulate --variation V1 --out /tmp/calibration.toml": "10 s",
    "rhhi calibrate gravity --simulate --non-interactive --out /tmp/calibration.toml": "36 s (10 poses)",
    "rhhi sim cohort --pairs 14 --out cohort/": "17 s",
}  # and the operator's sequences: ~13 s a block (a 5 s bias capture at x1)


# --------------------------------------------------------------------------------------------- extraction
@dataclass(frozen=True)
class DocCommand:
    file: str  # relative to the repository
    line: int
    block: int  # the line of its block's opening fence
    text: str  # as documented: the trailing comment stripped, continuation lines joined

    @property
    def id(self) -> str:
        return f"{self.file}:{self.line}"

    @property
    def key(self) -> str:
        """The text with the console script written `rhhi`."""
        head, _, rest = self.text.partition(" ")
        return f"rhhi {rest}".rstrip() if head == ".venv/bin/rhhi" else self.text

    @property
    def tokens(self) -> list[str]:
        return shlex.split(self.key)

    @property
    def argv(self) -> list[str]:
        """The arguments after `rhhi` / `./run`, without a `> FILE` redirection."""
        words = self.tokens[1:]
        return words[: words.index(">")] if ">" in words else words

    @property
    def is_synopsis(self) -> bool:
        return re.search(r"\[\s*-{1,2}[A-Za-z]", self.text) is not None


def _strip_comment(line: str) -> str:
    """The line without a trailing shell `# comment` (a # at the start or after a blank, outside quotes)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def extract(path: Path) -> list[DocCommand]:
    rel = path.relative_to(ROOT).as_posix()
    found: list[list] = []  # [line, block, text, last line, indentation]
    fence: tuple[int, str] | None = None  # (opening line, info string) inside a fenced block
    for number, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        stripped = raw.strip()
        if stripped.startswith("```") and (fence is None or stripped.strip("`") == ""):  # a closer has no info
            info = stripped.strip("`").strip().split()
            fence = (number, info[0].lower() if info else "") if fence is None else None
            continue
        if fence is None or fence[1] not in SHELL_FENCES:
            continue
        text = _strip_comment(stripped.removeprefix("$ "))  # a console prompt is not part of the command
        indent = len(raw) - len(raw.lstrip())
        last = found[-1] if found else None
        if (
            text
            and last
            and last[1] == fence[0]
            and last[3] == number - 1
            and (indent > last[4] or last[2].endswith("\\"))
        ):
            last[2] = f"{last[2].removesuffix(chr(92)).rstrip()} {text}"  # a continuation line
            last[3] = number
        elif text.split(" ", 1)[0] in PREFIXES:
            found.append([number, fence[0], text, number, indent])
    return [DocCommand(rel, line, block, text) for line, block, text, *_ in found]


COMMANDS = [command for doc in DOCS for command in extract(doc)]
BY_ID = {c.id: c for c in COMMANDS}


def _is_operator_step(cmd: DocCommand) -> bool:
    argv = cmd.argv
    return (
        argv[:2] == ["daq", "ctl"]
        and len(argv) > 2
        and argv[2] != "status"
        and not ({"--config", "--socket"} & {a.split("=", 1)[0] for a in argv})
    )


# The README's "Before each session" (the block that starts from `rhhi config init`) is walked as one sequence,
# every line in its own process, in a private network namespace with the simulated lab as the devices:
# tests/lab_walk.py says how and what it substitutes. Its lines that need a person or a lone new sensor are in
# PARSE_ONLY.
LAB_WALK_START = "rhhi config init --out lab.toml"


def _in_lab_walk(cmd: DocCommand) -> bool:
    first = next((c for c in COMMANDS if c.file == cmd.file and c.block == cmd.block), None)
    return cmd.file == "README.md" and first is not None and first.key == LAB_WALK_START and _parse_only(cmd) is None


def _operator_name(cmd: DocCommand) -> str:
    """The directory (and daemon log) of the operator's sequence `cmd` belongs to: one per block."""
    return f"operator-{cmd.file.replace('/', '-')}-{cmd.block}"


def _known_bug(cmd: DocCommand) -> tuple[str, str, tuple[str, str]] | None:
    return next((bug for fragment, bug in KNOWN_BUGS.items() if fragment in cmd.text), None)


def _expect(cmd: DocCommand, ok: bool, detail: str) -> None:
    """Assert `ok`; for a KNOWN_BUGS command, xfail on its known failure and fail once it works (strict)."""
    bug = _known_bug(cmd)
    if bug is None:
        assert ok, detail
    elif ok:
        pytest.fail(f"{cmd.id}: `{cmd.text}` works now; drop its entry from KNOWN_BUGS ({bug[0]})")
    elif bug[1] in detail:
        pytest.xfail(f"known bug: {bug[0]}")
    else:
        pytest.fail(detail)


# --------------------------------------------------------------------------------------------- parse checks
@functools.cache
def _parser() -> argparse.ArgumentParser:
    from rhhi.cli import build_parser

    return build_parser()[0]


def _parse(argv: list[str]) -> argparse.Namespace:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return _parser().parse_args(argv)
        except SystemExit as exc:
            message = err.getvalue().strip().splitlines()
            pytest.fail(f"`rhhi {shlex.join(argv)}`: the parser refuses it (exit {exc.code}): {message[-1:]}")


@functools.cache
def _run_help() -> str:
    proc = subprocess.run([str(ROOT / "run"), "help"], capture_output=True, text=True, timeout=60, env=ENV)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _subcommand(argv: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The parser of the subcommand argv names (`daq run` -> rhhi daq run's), and the words naming it."""
    parser, path = _parser(), []
    for word in argv:
        sub = _subparsers(parser)
        if sub is None or word not in sub.choices:
            break
        parser = sub.choices[word]
        path.append(word)
    return parser, path


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction | None:
    return next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)


def _check_synopsis(cmd: DocCommand) -> None:
    parser, path = _subcommand(cmd.argv)
    assert path, f"{cmd.id}: `{cmd.argv[0]}` is not an rhhi subcommand"
    flags = re.findall(r"(?<![\w-])-{1,2}[A-Za-z][\w-]*", cmd.text)
    unknown = [f for f in flags if f not in parser._option_string_actions]
    assert not unknown, f"{cmd.id}: `rhhi {' '.join(path)}` has no {', '.join(unknown)}"


def _check_ctl_request(cmd: DocCommand, args: argparse.Namespace) -> None:
    """The request `rhhi daq ctl` would send is one the daemon's control protocol accepts."""
    from daq.control import parse_request
    from daq.errors import ControlError

    parse_params = importlib.import_module(args.func.__module__).parse_params  # ctl's own key=value reading
    try:
        request = {"cmd": args.command, **parse_params(args.params, args.command)}
        parse_request(json.dumps(request).encode())
    except ControlError as exc:
        _expect(cmd, False, f"{cmd.id}: `{cmd.text}`: the daemon would refuse it: {exc}")
    else:
        _expect(cmd, True, "")


def _check_evaluate_params(args: argparse.Namespace) -> None:
    """`rhhi evaluate`'s learners exist and take the --param values given (the fits themselves are not run)."""
    from learners import registry
    from learners.params import parse_learner_names, parse_learner_params

    learners = parse_learner_names(args.learners)
    params = parse_learner_params(args.param, learners)
    for name in learners:
        registry.create_learner(name, **params[name])


def test_the_docs_have_command_lines() -> None:
    assert len(COMMANDS) >= 20, [c.id for c in COMMANDS]
    assert {c.file for c in COMMANDS} >= {"README.md", "docs/daemon.md", "docs/lab-config.md"}
    assert len(BY_ID) == len(COMMANDS)


def _parse_only(cmd: DocCommand) -> str | None:
    """Why `cmd` is only parse-checked, if PARSE_ONLY lists it (at its id, with its text)."""
    text, why = PARSE_ONLY.get(cmd.id, (None, None))
    return why if text == cmd.key else None


def test_parse_only_names_documented_commands() -> None:
    moved = {}
    for id_, (text, _) in PARSE_ONLY.items():
        if id_ not in BY_ID or BY_ID[id_].key != text:
            file = id_.rsplit(":", 1)[0]
            moved[id_] = (text, [c.id for c in COMMANDS if c.file == file and c.key == text] or "gone")
    assert not moved, f"PARSE_ONLY entries whose line no longer holds that command (id: (command, now at)): {moved}"
    executed = [i for i in PARSE_ONLY if BY_ID[i].key in EXECUTED or _is_operator_step(BY_ID[i])]
    assert not executed, f"these are executed; drop them from PARSE_ONLY: {executed}"


@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: c.id)
def test_parses(cmd: DocCommand) -> None:
    if cmd.tokens[0] == "./run":
        job = cmd.argv[0] if cmd.argv else "help"
        assert re.search(rf"(?m)^\s*\./run {re.escape(job)}\b", _run_help()), f"`./run help` lists no {job!r}"
        return
    assert cmd.argv, f"{cmd.id}: a bare `rhhi`"
    if cmd.is_synopsis:
        _check_synopsis(cmd)
        return
    args = _parse(cmd.argv)
    parser, path = _subcommand(cmd.argv)
    assert _subparsers(parser) is None and getattr(args, "func", None) is not None, (
        f"{cmd.id}: `{cmd.text}` is no complete command: `rhhi {' '.join(path)}` wants an action (it prints help)"
    )
    if getattr(args, "daq_command", None) == "ctl":
        _check_ctl_request(cmd, args)
    if cmd.argv[0] == "evaluate":
        _check_evaluate_params(args)


# --------------------------------------------------------------------------------------------- execution
class Workspace:
    """The test's working directory; every command runs there once (the same text in two docs: one run)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.results: dict[str, subprocess.CompletedProcess[str]] = {}  # by key (by id for operator steps)
        self.daemons: list[subprocess.Popen[str]] = []
        self.logs: dict[str, Path] = {}
        self.walk: dict[str, dict] = {}

    def argv(self, text: str) -> list[str]:
        return shlex.split(text.replace("{tmp}", shlex.quote(str(self.root))))

    def rhhi(self, text: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
        words = self.argv(text)[1:]
        target = None
        if ">" in words:
            at = words.index(">")
            words, target = words[:at], words[at + 1]
        cwd = cwd or self.root
        proc = subprocess.run(
            [*RHHI, *words],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
            env=ENV,
            stdin=subprocess.DEVNULL,
        )
        if target is not None:
            (cwd / target).write_text(proc.stdout, encoding="utf-8")
        return proc

    def background(self, argv: list[str], cwd: Path, name: str) -> subprocess.Popen[str]:
        self.logs[name] = cwd / f"{name}.log"
        log = self.logs[name].open("w", encoding="utf-8")
        proc = subprocess.Popen(
            argv, cwd=cwd, stdout=log, stderr=subprocess.STDOUT, text=True, env=ENV, stdin=subprocess.DEVNULL
        )
        log.close()
        self.daemons.append(proc)
        return proc

    @staticmethod
    def wait_for_socket(path: Path, proc: subprocess.Popen[str], timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not path.is_socket() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)

    def execute(self, key: str) -> subprocess.CompletedProcess[str]:
        if key not in self.results:
            for first in PREREQUISITES.get(key, ()):
                self.execute(first)
            if key in (DAQ_RUN, DAQ_STATUS):
                self._recorded_session()
            else:
                if key == "rhhi recover killed.mcap fixed.mcap":
                    self._killed_recording()
                self.results[key] = self.rhhi(EXECUTED[key].text)
        return self.results[key]

    def _recorded_session(self) -> None:
        """README's pair: the simulated session, and `rhhi daq ctl status` in another terminal while it runs."""
        daemon = self.background([*RHHI, *self.argv(EXECUTED[DAQ_RUN].text)[1:]], self.root, "daq-run")
        self.wait_for_socket(self.root / "ctl.sock", daemon)
        self.results[DAQ_STATUS] = self.rhhi(EXECUTED[DAQ_STATUS].text)
        status = daemon.wait(timeout=TIMEOUT_S)
        self.results[DAQ_RUN] = subprocess.CompletedProcess(daemon.args, status, self.logs["daq-run"].read_text(), "")

    def _killed_recording(self) -> None:
        sessions = sorted((self.root / "recordings").glob("*.mcap"))  # DAQ_RUN's --out
        assert sessions, f"no recorded session to cut: {self.results[DAQ_RUN].stdout[-2000:]}"
        data = sessions[0].read_bytes()
        (self.root / "killed.mcap").write_bytes(data[: len(data) * 2 // 3])

    def lab_walk_step(self, cmd: DocCommand) -> subprocess.CompletedProcess[str]:
        from tests import lab_walk

        if "lab-walk" not in self.logs:
            if not lab_walk.netns_available():
                pytest.skip("the README's lab walk needs `unshare -n` and msgpack (udp_multicast CAN across processes)")
            where = self.root / "lab-walk"
            where.mkdir(exist_ok=True)
            self.logs["lab-walk"] = where / "daemon.log"
            steps = [(c.id, c.key) for c in COMMANDS if _in_lab_walk(c) and c.block == cmd.block]
            self.walk = lab_walk.walk(where, RHHI, steps, ENV)
        if cmd.id not in self.walk:
            pytest.fail(f"{cmd.id}: the walk stopped before it (see its first failure)")
        r = self.walk[cmd.id]
        return subprocess.CompletedProcess(r["args"], r["returncode"], r["stdout"], r["stderr"])

    def operator_step(self, cmd: DocCommand) -> subprocess.CompletedProcess[str]:
        if _operator_name(cmd) not in self.logs:  # its block has not run yet
            self._operator_block(
                [c for c in COMMANDS if c.file == cmd.file and c.block == cmd.block and _is_operator_step(c)]
            )
        if cmd.id not in self.results:
            pytest.fail(f"{cmd.id}: the operator's sequence stopped before it (see its first failure)")
        return self.results[cmd.id]

    def _operator_block(self, steps: list[DocCommand]) -> None:
        name = _operator_name(steps[0])
        where = self.root / name
        where.mkdir(exist_ok=True)  # its cwd: the daemon's calibration.toml (bias.capture saves there) and sessions/
        sock = where / "ctl.sock"
        daemon = self.background([sys.executable, "-c", OPERATOR_DAEMON, str(sock), "sessions"], where, name)
        self.wait_for_socket(sock, daemon)

        def on_socket(key: str) -> str:
            return f"rhhi daq ctl --socket {shlex.quote(str(sock))}{key.removeprefix('rhhi daq ctl')}"

        try:
            for step in steps:
                result = self.rhhi(on_socket(step.key), cwd=where)
                self.results[step.id] = result
                bug = _known_bug(step)
                if result.returncode != 0 and bug is not None and bug[1] in result.stdout:
                    self.rhhi(on_socket(re.sub(*bug[2], step.key)), cwd=where)  # so the sequence goes on
            self.rhhi(on_socket("rhhi daq ctl shutdown"), cwd=where)
            daemon.wait(timeout=60)
        finally:
            if daemon.poll() is None:
                daemon.kill()
                daemon.wait()

    def close(self) -> None:
        for proc in self.daemons:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("docs")
    short = len(str(root)) > 60  # its control sockets' paths must stay under AF_UNIX's 108 bytes
    if short:
        root = Path(tempfile.mkdtemp(prefix="rhhi-docs-"))
    ws = Workspace(root)
    yield ws
    ws.close()
    if short:
        shutil.rmtree(root, ignore_errors=True)


def _judge(cmd: DocCommand, result: subprocess.CompletedProcess[str], logs: str = "") -> tuple[bool, str]:
    problems = [] if result.returncode == 0 else [f"exit status {result.returncode}"]
    pattern = EXPECT_STDOUT.get(cmd.key)
    if pattern is not None and not re.search(pattern, result.stdout):
        problems.append(f"stdout does not match {pattern!r}")
    if cmd.argv[:2] == ["daq", "ctl"]:
        try:
            if json.loads(result.stdout).get("ok") is not True:
                problems.append('the reply is not "ok": true')
        except ValueError:
            problems.append("the reply is no JSON object")
    detail = (
        f"{cmd.id}: `{cmd.text}` ran as `{shlex.join(map(str, result.args))}`: {'; '.join(problems)}\n"
        f"--- stdout\n{result.stdout[-3000:]}\n--- stderr\n{result.stderr[-3000:]}{logs}"
    )
    return not problems, detail


def _run_params() -> list:
    params = []
    for cmd in COMMANDS:
        if _parse_only(cmd) is not None:
            continue
        slow = cmd.key in SLOW or _is_operator_step(cmd)
        params.append(pytest.param(cmd, id=cmd.id, marks=[pytest.mark.slow] if slow else []))
    return params


@pytest.mark.parametrize("cmd", _run_params())
def test_runs(cmd: DocCommand, workspace: Workspace) -> None:
    logs = ""
    if _in_lab_walk(cmd):
        result = workspace.lab_walk_step(cmd)
    elif cmd.key in EXECUTED:
        result = workspace.execute(cmd.key)
    elif _is_operator_step(cmd):
        result = workspace.operator_step(cmd)
        log = workspace.logs.get(_operator_name(cmd))
        logs = f"\n--- the daemon\n{log.read_text()[-3000:]}" if log is not None else ""
    else:
        pytest.fail(
            f"{cmd.id}: `{cmd.text}` is neither executed by this test (EXECUTED) nor listed in PARSE_ONLY "
            "(id -> (command, why)); a documented command must be checked (a moved line: update its id)"
        )
    _expect(cmd, *_judge(cmd, result, logs))
