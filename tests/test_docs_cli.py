"""The commands the docs show against the real command line (fast: nothing is run).

Every ``sourceseek ...`` invocation in a fenced shell block or an inline code span of README.md, docs/*.md
and examples/sweeps/README.md is parsed (``\\`` continuations, ``$ `` prompts, ``.venv/bin/sourceseek``,
``python -m sourceseek``, ``a|b`` alternatives, ``[--opt VALUE]`` brackets, ``--opt=value``) and checked
against the click tree of ``sourceseek.cli.app``: the subcommand exists, every option exists on it (short
forms, ``--x/--no-x`` pairs and ``--help`` included) and suits ``train``'s kind, option values the library
can judge (detectors, loop presets, backgrounds, camera models and schedules, regimes, ECA variants, RT-DETR
architectures, training kinds) are ones it accepts, and repository files the docs name (``examples/...``,
``benchmarks/...``, ``scripts/...``) exist. Every subcommand's ``--help`` exits 0 and every option has help.
Beside the commands: ``python benchmarks/X.py --flag`` lines name a script that has those options, a flag
quoted alone in the docs' code is some command's or script's, relative links reach a file and heading, and
the Python names the docs' code uses (``ss.simulate``, ``sourceseek.control.LoopConfig``) exist. In the
package itself, flags named in help texts and messages ("write e.g. --start 10,30") are real ones.
A failure names the doc file, the line, the command and the fix (the closest existing name).
"""

from __future__ import annotations

import difflib
import glob
import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from sourceseek.cli import OLD_SPELLINGS, app

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "examples" / "sweeps" / "README.md"]
SHELL_LANGS = {"", "bash", "sh", "shell", "console", "zsh"}
REPO_DIRS = ("examples", "benchmarks", "scripts", "src", "tests", "docs")
# A documentation placeholder (FILE, DIR, SPEC.toml, B, MS, <name>, ...): not checked as a value or a file.
PLACEHOLDER = re.compile(r"^(?:[A-Z][A-Z0-9_]*(?:\.[a-z]+)?|<[^>]*>|\.\.\.|…)$")
ROOT_CMD = typer.main.get_command(app)

# Flags in the docs' code that belong to no sourceseek command and no repository script: another tool's.
OTHER_TOOLS_FLAGS = {"--nworkers", "--nthreads",  # `dask worker` (docs/sweeps.md)
                     "--option"}  # a table heading's placeholder (docs/closedloop.md)
# (file, flag) that a message names though no command has it; reported in /work/notes/OWNERS.md (2026-12-21).
# Remove an entry when its message is fixed (the test below says so).
KNOWN_STALE_MESSAGES: set[tuple[str, str]] = set()  # (file, flag) pairs a message may name though no command has it


# ------------------------------------------------------------------------------------------ extraction
@dataclass(frozen=True)
class Snippet:
    doc: str  # path relative to the repository
    line: int  # 1-based line where the snippet starts
    text: str  # one logical line (continuations joined, prompt stripped)
    inline: bool


def _strip_comment(line: str) -> str:
    """``line`` without a shell comment (``#`` at a word start, outside quotes)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def snippets(path: Path, text: str | None = None, *, every_language: bool = False) -> list[Snippet]:
    """The shell lines of ``path``'s fenced blocks (every block's lines with ``every_language``) and its inline
    code spans, with their line numbers."""
    text = path.read_text(encoding="utf-8") if text is None else text
    doc = str(path.relative_to(ROOT)) if path.is_absolute() and ROOT in path.parents else str(path)
    out: list[Snippet] = []
    lines = text.split("\n")
    prose = list(lines)
    fence = None  # (marker, language)
    pending, start = "", 0
    for i, line in enumerate(lines):
        stripped = line.strip()
        m = re.match(r"^(`{3,}|~{3,})\s*([\w+-]*)", stripped)
        if fence is None and m:
            fence = (m.group(1), m.group(2).lower())
            prose[i] = ""
            continue
        if fence is not None:
            prose[i] = ""
            if stripped.startswith(fence[0]) and not stripped[len(fence[0]):].strip():
                fence = None
                continue
            if fence[1] not in SHELL_LANGS:
                if every_language and line.strip():
                    out.append(Snippet(doc, i + 1, line.strip(), inline=False))
                continue
            body = _strip_comment(line).rstrip()
            if not pending:
                start = i + 1
                body = re.sub(r"^\s*[$%>]\s+", "", body)
            if body.endswith("\\"):
                pending += body[:-1] + " "
                continue
            logical = (pending + body).strip()
            pending = ""
            if logical:
                out.append(Snippet(doc, start, logical, inline=False))
    prose_text = "\n".join(prose)
    for m in re.finditer(r"(?<!`)(`+)(?!`)(.+?)(?<!`)\1(?!`)", prose_text, flags=re.S):
        body = m.group(2)
        if "\n\n" in body:  # a span never crosses a paragraph
            continue
        line = prose_text.count("\n", 0, m.start()) + 1
        out.append(Snippet(doc, line, " ".join(body.split()), inline=True))
    return out


def _tokens(text: str) -> list[str]:
    text = re.sub(r"<[^<>\n]*>", lambda m: m.group(0).replace(" ", "_"), text)  # `-b <10 backgrounds>`: one word
    lex = shlex.shlex(text, posix=True)
    lex.whitespace_split, lex.commenters = True, ""
    try:
        return list(lex)
    except ValueError:  # an unbalanced quote in prose: plain words
        return text.split()


@dataclass(frozen=True)
class Invocation:
    snippet: Snippet
    args: tuple[str, ...]  # after "sourceseek"
    via_module: bool  # python -m sourceseek


def invocations(snippet: Snippet) -> list[Invocation]:
    """The ``sourceseek`` invocations in one snippet (each segment of ``&&``, ``||``, ``;``, ``|``)."""
    out = []
    seg: list[str] = []
    for tok in [*_tokens(snippet.text), "&&"]:
        if tok not in ("&&", "||", ";", "|"):
            seg.append(tok)
            continue
        i = 0
        while i < len(seg) and re.match(r"^[A-Za-z_][A-Za-z0-9_]*=", seg[i]):  # VAR=value prefixes
            i += 1
        if i < len(seg):
            head = seg[i]
            if Path(head).name == "sourceseek":
                out.append(Invocation(snippet, tuple(seg[i + 1:]), False))
            elif (re.match(r"^(.*/)?python[0-9.]*$", head) and seg[i + 1:i + 3] == ["-m", "sourceseek"]):
                out.append(Invocation(snippet, tuple(seg[i + 3:]), True))
            elif (snippet.inline and not out and head in ROOT_CMD.commands and len(seg) > i + 1
                  and seg[i + 1].startswith("--")):  # `reproduce --schedule TEXT`: a subcommand's option in prose
                out.append(Invocation(snippet, tuple(seg[i:]), False))
        seg = []
        if snippet.inline:  # a span is a command only from its first word
            break
    return out


def script_invocations(snippet: Snippet) -> list[tuple[Path, list[str]]]:
    """``python benchmarks/X.py --flag ...`` (or a bare ``X.py --flag`` in prose): the script and its words."""
    out = []
    words = _tokens(snippet.text)
    for i, w in enumerate(words):
        if (not w.endswith(".py") or PLACEHOLDER.match(Path(w).stem)  # benchmarks/X.py: a placeholder
                or "/" in w and not re.match(rf"^(?:\./)?(?:{'|'.join(REPO_DIRS)})/", w)):
            continue
        if "/" in w:
            if i == 0 or not re.match(r"^(.*/)?python[0-9.]*$", words[i - 1]):
                continue
            script = ROOT / w
        elif i == 0 and snippet.inline and len(words) > 1 and words[1].startswith("--"):
            found = [ROOT / d / w for d in ("benchmarks", "scripts", "examples") if (ROOT / d / w).is_file()]
            if len(found) != 1:
                continue
            script = found[0]
        else:
            continue
        rest = []
        for x in words[i + 1:]:
            if x in ("&&", "||", ";", "|"):
                break
            rest.append(x)
        out.append((script, rest))
    return out


def check_script(snippet: Snippet, script: Path, words: list[str]) -> list[str]:
    """Problems of a documented script command: the script exists and defines each ``--flag`` it is given."""
    where = f"{snippet.doc}:{snippet.line}: `{snippet.text[:100]}`"
    if not script.is_file():
        return [f"{where}: {script.relative_to(ROOT)} is not in the repository" + _closest_file(
            str(script.relative_to(ROOT)))]
    source = script.read_text(encoding="utf-8")
    defined = set(re.findall(r"[\"'](--[a-z][a-z0-9-]*)[\"']", source))
    problems = []
    for w in words:
        flag = _clean(w).partition("=")[0]
        if re.match(r"^--[a-z]", flag) and flag != "--help" and flag not in defined:
            problems.append(f"{where}: {script.relative_to(ROOT)} has no option {flag}{_closest(flag, defined)}")
    return problems


def all_invocations() -> list[Invocation]:
    return [inv for doc in DOCS for sn in snippets(doc) for inv in invocations(sn)]


# ------------------------------------------------------------------------------------------ checking
def _closest(word: str, choices) -> str:
    near = difflib.get_close_matches(word, sorted(choices), n=1, cutoff=0.5)
    return f"; did you mean {near[0]}?" if near else f"; it has: {', '.join(sorted(choices))}"


def _params(cmd) -> list:
    """``cmd``'s parameters, ``--help`` included (typer ships its own click: duck-typed, no isinstance)."""
    return cmd.get_params(cmd.context_class(cmd))


def _is_group(cmd) -> bool:
    return hasattr(cmd, "commands")


def _commands(cmd=ROOT_CMD, path=()):
    """(path, command) for the root and every subcommand, nested ones included."""
    yield path, cmd
    if _is_group(cmd):
        for sub_name, sub in cmd.commands.items():
            yield from _commands(sub, (*path, sub_name))


def _opts(cmd) -> dict:
    found = {}
    for p in _params(cmd):
        if p.param_type_name == "option":
            for o in (*p.opts, *p.secondary_opts):
                found[o] = p
    return found


def _repo_path_problem(value: str) -> str | None:
    """A problem when ``value`` names a repository file (examples/..., benchmarks/...) that is not there."""
    v = value.strip("[](),.;:'\"")
    if not re.match(rf"^(?:\./)?(?:{'|'.join(REPO_DIRS)})/[\w./*{{}},@-]+$", v) or "..." in v:
        return None
    if PLACEHOLDER.match(Path(v).name) or PLACEHOLDER.match(Path(v).stem):  # examples/sweeps/NAME.toml
        return None
    m = re.search(r"\{([^{}]*)\}", v)
    patterns = [v[:m.start()] + alt + v[m.end():] for alt in m.group(1).split(",")] if m else [v]
    for pat in patterns:
        if not glob.glob(str(ROOT / pat)):
            return f"file {pat} is not in the repository" + _closest_file(pat)
    return None


def _closest_file(pat: str) -> str:
    parent = (ROOT / pat).parent
    names = [p.name for p in parent.iterdir()] if parent.is_dir() else []
    near = difflib.get_close_matches(Path(pat).name, names, n=1, cutoff=0.5)
    return f"; did you mean {Path(pat).parent / near[0]}?" if near else ""


def _value_checks():
    """option name -> check(value) -> problem or None, from the library's own lists and parsers."""
    from sourceseek import cli
    from sourceseek import config as cfg
    from sourceseek.closedloop.adapter import BASELINES, STOPS
    from sourceseek.errors import SourceseekError
    from sourceseek.loopconfig import LOOP_PRESET_NAMES
    from sourceseek.perception.eca import ECA_VARIANTS
    from sourceseek.perception.regimes import parse_regime
    from sourceseek.perception.train_options import RTDETR_ARCHS
    from sourceseek.world.background import list_backgrounds
    from sourceseek.world.camera_levels import parse_degrade_mix
    from sourceseek.world.camera_model import parse_degrade
    from sourceseek.world.camera_schedule import parse_schedule

    def one_of(choices, what):
        def check(v):
            return None if v in choices else f"{what} {v!r} does not exist" + _closest(v, choices)
        return check

    def parsed(fn, what):
        def check(v):
            try:
                fn(v)
            except (SourceseekError, ValueError) as exc:
                return f"{what} {v!r} is refused: {exc}"
            return None
        return check

    backgrounds = set(list_backgrounds())

    def background(v):
        for item in v.split(","):
            if Path(item).suffix or PLACEHOLDER.match(item):  # an image file of the user's (or a repo one)
                problem = _repo_path_problem(item)
            else:
                problem = one_of(backgrounds, "background")(item)
            if problem:
                return problem
        return None

    def degrade(v):
        if ";" in v or re.search(r"(^|;)\s*[\d.]+s(\.\.[\d.]+s)?=", v):
            return parsed(parse_schedule, "camera schedule")(v)
        return parsed(parse_degrade, "camera model")(v)

    def eca(v):
        return None if v.endswith(".onnx") else one_of(ECA_VARIANTS, "ECA variant")(v)

    def loops(v):
        return next((p for p in map(one_of(LOOP_PRESET_NAMES, "loop preset"), v.split(",")) if p), None)

    return {
        "--detector": one_of(cfg.POSITION_SOURCES, "position source"),
        "--detectors": lambda v: next((p for p in map(one_of(cfg.POSITION_SOURCES, "position source"),
                                                      v.split(",")) if p), None),
        "--loop": one_of(LOOP_PRESET_NAMES, "loop preset"),
        "--loops": loops,
        "--between-frames": one_of(cfg.BETWEEN_FRAMES_MODES, "between-frames mode"),
        "--background": background, "--backgrounds": background, "-b": background,
        "--degrade": degrade,
        "--degrade-mix": parsed(parse_degrade_mix, "degrade mix"),
        "--regime": parsed(parse_regime, "regime"),
        "--eca": eca,
        "--arch": one_of(RTDETR_ARCHS, "RT-DETR architecture"),
        "--stop": one_of(STOPS, "stop rule"),
        "--baseline": one_of([b for b in BASELINES if b], "baseline"),
        "--controller": parsed(cfg.ControllerConfig().with_items, "controller gains"),
        "--start": parsed(cli._parse_start, "start"),
    }


def _kind_only(param) -> str | None:
    """train's options for one kind only, as their help says: "eca" or "detectors"."""
    text = (getattr(param, "help", None) or "").lower()
    if text.startswith("eca only"):
        return "eca"
    if text.startswith("yolo, rtdetr only"):
        return "detectors"
    return None


def check_invocation(inv: Invocation, value_checks=None) -> list[str]:
    """Problems of one documented invocation, each a full sentence naming the doc, line and command."""
    value_checks = _value_checks() if value_checks is None else value_checks
    where = f"{inv.snippet.doc}:{inv.snippet.line}: `sourceseek {' '.join(inv.args)}`"
    problems: list[str] = []
    if inv.via_module:
        problems.append(f"{where}: `python -m sourceseek` does not run (the package has no __main__.py); "
                        "write `sourceseek ...` instead")
    _walk(ROOT_CMD, ["sourceseek"], list(inv.args), where, problems, value_checks)
    if not problems and not inv.snippet.inline:
        problems += _parse_problems(inv, where)
    return problems


def _parse_problems(inv: Invocation, where: str) -> list[str]:
    """A whole command of a shell block, parsed as the CLI parses it (types, required options, arguments) and,
    for run and reproduce, its loop options through LoopConfig (e.g. ``--gate-px off``). Skipped where the
    line shows alternatives (``a|b``), placeholders (FILE, DIR) or brackets."""
    args = list(inv.args)
    if (not args or args[0] not in ROOT_CMD.commands
            or any("|" in a or "[" in a or PLACEHOLDER.match(a) or PLACEHOLDER.match(Path(a).stem) for a in args)):
        return []
    cmd = ROOT_CMD.commands[args[0]]
    try:
        ctx = cmd.make_context(args[0], args[1:])
    except typer.Exit:  # --help
        return []
    except typer.exceptions.TyperException as exc:  # click's UsageError and BadParameter, vendored by typer
        text = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        return [f"{where}: the CLI refuses it: {text}"]
    if args[0] in ("run", "reproduce"):
        from sourceseek.cli import _loop_overrides
        from sourceseek.errors import SourceseekError
        from sourceseek.loopconfig import LoopConfig

        loop = {k: v for k, v in ctx.params.items() if k in LoopConfig.option_names()}
        presets = (ctx.params.get("loop") or "robust",) if args[0] == "run" else ctx.params["loops"].split(",")
        for preset in presets:
            try:
                LoopConfig.from_preset(preset, **_loop_overrides(**loop))
            except SourceseekError as exc:
                return [f"{where}: the loop options are refused: {exc}"]
    return []


def _clean(tok: str) -> str:
    return tok.strip("[]")


def _walk(cmd, path, args, where, problems, value_checks):
    opts = _opts(cmd)
    name = " ".join(path)
    kind = None
    i = 0
    while i < len(args):
        tok = _clean(args[i])
        i += 1
        if not tok or tok in ("...", "…"):
            continue
        if tok.startswith("-") and len(tok) > 1 and not re.match(r"^-\d", tok):
            flag, eq, inline_value = tok.partition("=")
            for f in flag.split("|"):
                old = OLD_SPELLINGS.get(path[-1], {})
                if f in old and f not in opts:  # it still works, but the docs show the canonical spelling
                    problems.append(f"{where}: {f} is the old spelling of {old[f]} in `{name}`: write {old[f]}")
                    continue
                if f not in opts:
                    problems.append(f"{where}: `{name}` has no option {f}{_closest(f, opts)}")
                    continue
                param = opts[f]
                only = _kind_only(param) if path[-1] == "train" else None
                if only and kind and ((only == "eca") != (kind == "eca")):
                    problems.append(f"{where}: {f} is not an option of `{name} {kind}` "
                                    f"(its help: {param.help.split(':')[0]})")
            param = opts.get(flag.split("|")[0])
            takes_value = param is not None and not param.is_flag and not param.count
            if takes_value:
                value = inline_value if eq else (_clean(args[i]) if i < len(args) else None)
                if not eq:
                    i += 1
                if value is not None:
                    _check_value(flag, value, where, problems, value_checks)
            continue
        if _is_group(cmd):
            if PLACEHOLDER.match(tok):  # e.g. `sourceseek --debug CMD`
                return
            names = tok.split("|")
            for sub in names:
                if sub not in cmd.commands:
                    problems.append(f"{where}: `{name}` has no subcommand {sub!r}{_closest(sub, cmd.commands)}")
            for sub in names:
                if sub in cmd.commands:
                    _walk(cmd.commands[sub], path + [sub], args[i:], where, problems, value_checks)
            return
        # a positional argument: train's kind, a file, a folder
        if name == "sourceseek train" and kind is None and not PLACEHOLDER.match(tok):
            from sourceseek.perception.train_options import TRAIN_KINDS

            for k in tok.split("|"):
                if k not in TRAIN_KINDS:
                    problems.append(f"{where}: `{name}` has no kind {k!r}{_closest(k, TRAIN_KINDS)}")
            kind = tok.split("|")[0] if len(tok.split("|")) == 1 else None
            continue
        problem = _repo_path_problem(tok)
        if problem:
            problems.append(f"{where}: {problem}")


def _check_value(flag, value, where, problems, value_checks):
    problem = _repo_path_problem(value)
    if problem:
        problems.append(f"{where}: {flag} {value}: {problem}")
        return
    check = value_checks.get(flag)
    if check is None or PLACEHOLDER.match(value) or value.startswith("$"):
        return
    for alt in value.split("|"):
        if PLACEHOLDER.match(alt):
            continue
        problem = check(alt)
        if problem:
            problems.append(f"{where}: {flag}: {problem}")


# ------------------------------------------------------------------------------------------ the tests
INVOCATIONS = all_invocations()


def test_the_docs_show_commands():
    """The extraction finds the commands (a parser that finds none would pass everything)."""
    assert len(INVOCATIONS) >= 60, len(INVOCATIONS)
    shown = {inv.args[0].split("|")[0] for inv in INVOCATIONS if inv.args}
    assert set(ROOT_CMD.commands) <= shown, sorted(set(ROOT_CMD.commands) - shown)


@pytest.mark.parametrize("doc", [str(d.relative_to(ROOT)) for d in DOCS])
def test_documented_commands_exist(doc):
    checks = _value_checks()
    problems = [p for inv in INVOCATIONS if inv.snippet.doc == doc for p in check_invocation(inv, checks)]
    assert not problems, f"{len(problems)} stale command(s) in {doc}:\n  " + "\n  ".join(problems)


@pytest.mark.parametrize("doc", [str(d.relative_to(ROOT)) for d in DOCS])
def test_documented_files_exist(doc):
    """Repository files named in code (examples/sweeps/*.toml, scenarios, benchmarks, scripts) exist."""
    problems = []
    for sn in snippets(ROOT / doc):
        for tok in _tokens(sn.text):
            problem = _repo_path_problem(tok)
            if problem:
                problems.append(f"{doc}:{sn.line}: `{sn.text[:80]}`: {problem}")
    assert not problems, "\n  ".join(problems)


@pytest.mark.parametrize("doc", [str(d.relative_to(ROOT)) for d in DOCS])
def test_documented_script_commands_exist(doc):
    """``python benchmarks/bench_sweep.py --rows ...``: the script is there and has those options."""
    problems = [p for sn in snippets(ROOT / doc) for script, words in script_invocations(sn)
                for p in check_script(sn, script, words)]
    assert not problems, "\n  ".join(problems)


def test_flags_named_in_the_docs_exist():
    """A flag quoted on its own in the docs' code (`--gate-score`, `--render-procs 1`) is one of a sourceseek
    command or of a script in benchmarks/, scripts/ or examples/."""
    known = _known_flags()
    problems = [f"{sn.doc}:{sn.line}: `{sn.text[:80]}`: {flag} is no sourceseek command's or script's option"
                f"{_closest(flag, known)}"
                for doc in DOCS for sn in snippets(doc)
                for flag in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", sn.text) if flag not in known]
    assert not problems, "\n  ".join(problems)


def _anchors(path: Path) -> set[str]:
    """GitHub's heading anchors of a Markdown file (lower case, punctuation dropped, spaces to dashes, -1, -2 ...)."""
    seen: dict[str, int] = {}
    out = set()
    in_fence = False
    for line in path.read_text(encoding="utf-8").split("\n"):
        if re.match(r"^\s*(```|~~~)", line):
            in_fence = not in_fence
        m = None if in_fence else re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            slug = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            out.add(slug if n == 0 else f"{slug}-{n}")
    return out


@pytest.mark.parametrize("doc", [str(d.relative_to(ROOT)) for d in DOCS])
def test_documented_links_resolve(doc):
    """Relative links (``[docs/results.md](results.md#closed-loop-sourceseek-reproduce)``) reach a file and,
    with an anchor, one of its headings."""
    path = ROOT / doc
    problems = []
    for i, line in enumerate(path.read_text(encoding="utf-8").split("\n"), 1):
        for target in re.findall(r"\]\(([^()\s]+)\)", line):
            if re.match(r"^[a-z]+:", target):
                continue
            file, _, anchor = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            if not dest.exists():
                problems.append(f"{doc}:{i}: link {target}: {file} does not exist")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                problems.append(f"{doc}:{i}: link {target}: no heading #{anchor}"
                                f"{_closest(anchor, _anchors(dest))}")
    assert not problems, "\n  ".join(problems)


def _module_names(file: Path, dotted: str) -> tuple[set[str], dict[str, set[str]], dict[str, str]]:
    """The names module ``dotted`` (``file``) defines at top level (defs, classes, assignments, imports,
    ``__all__``, the keys of a lazy ``__getattr__`` map), each class's attributes, and where imported names
    come from (``{"LoopConfig": "sourceseek.loopconfig.LoopConfig"}``); read with ast, nothing imported."""
    import ast

    tree = ast.parse(file.read_text(encoding="utf-8"))
    names: set[str] = set()
    classes: dict[str, set[str]] = {}
    origins: dict[str, str] = {}
    package = dotted if file.name == "__init__.py" else dotted.rpartition(".")[0]
    lazy = any(isinstance(n, ast.FunctionDef) and n.name == "__getattr__" for n in tree.body)
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            names.add(node.name)
        elif isinstance(node, ast.ClassDef):
            names.add(node.name)
            classes[node.name] = {n.name for n in node.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
            classes[node.name] |= {t.id for n in node.body if isinstance(n, (ast.Assign, ast.AnnAssign))
                                   for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
                                   if isinstance(t, ast.Name)}
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                if isinstance(t, ast.Name):
                    names.add(t.id)
                    if isinstance(node.value, (ast.List, ast.Tuple)) and t.id == "__all__":
                        names |= {e.value for e in node.value.elts if isinstance(e, ast.Constant)}
                    if lazy and isinstance(node.value, ast.Dict):
                        for k, v in zip(node.value.keys, node.value.values):
                            if isinstance(k, ast.Constant):
                                names.add(k.value)
                                if isinstance(v, ast.Constant) and str(v.value).startswith("sourceseek"):
                                    origins[k.value] = f"{v.value}.{k.value}"
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
            if isinstance(node, ast.ImportFrom):
                base = package.split(".")
                base = base[:len(base) - node.level + 1] if node.level else []
                source = ".".join([*base, *([node.module] if node.module else [])])
                if source.startswith("sourceseek"):
                    origins.update({a.asname or a.name: f"{source}.{a.name}" for a in node.names})
    return names, classes, origins


def _api_problem(dotted: str, _depth: int = 0) -> str | None:
    """A problem when ``sourceseek.a.b.Name[.attr]`` names no module, function, class or class attribute."""
    parts = dotted.split(".")
    here = ROOT / "src" / "sourceseek"
    module = here / "__init__.py"
    for k, part in enumerate(parts[1:], 1):
        if (here / part / "__init__.py").is_file():
            here, module = here / part, here / part / "__init__.py"
            continue
        if (here / f"{part}.py").is_file() and module.parent == here:
            module = here / f"{part}.py"
            here = here / "__nofolder__"
            continue
        names, classes, origins = _module_names(module, ".".join(parts[:k]))
        if part not in names:
            return f"{'.'.join(parts[:k])} has no {part}" + _closest(part, {n for n in names if not n.startswith("_")})
        rest = parts[k + 1:]
        if rest and part in origins and _depth < 5:  # re-exported: look where it is defined
            return _api_problem(".".join([origins[part], *rest]), _depth + 1)
        if rest and part in classes and rest[0] not in classes[part]:
            return f"{'.'.join(parts[:k + 1])} has no attribute {rest[0]}" + _closest(rest[0], classes[part])
        return None
    return None


@pytest.mark.parametrize("doc", [str(d.relative_to(ROOT)) for d in DOCS])
def test_documented_python_names_exist(doc):
    """``ss.simulate``, ``sourceseek.control.LoopConfig``, ``from sourceseek.envs import HybridESPolicy``: the
    modules, functions and classes the docs' code names exist (read with ast: fast, nothing imported)."""
    problems = []
    for sn in snippets(ROOT / doc, every_language=True):
        text = sn.text
        names = [m.group(0) for m in re.finditer(r"(?<![\w./~-])sourceseek(?:\.[A-Za-z_]\w*)+", text)]
        names += ["sourceseek." + m.group(1) for m in re.finditer(r"(?<![\w.])ss\.([A-Za-z_]\w*)", text)]
        for m in re.finditer(r"from (sourceseek(?:\.\w+)*) import ([\w, ()]+)", text):
            names += [f"{m.group(1)}.{n.strip().split(' ')[0]}" for n in m.group(2).strip("()").split(",") if n.strip()]
        for name in dict.fromkeys(names):
            problem = _api_problem(name)
            if problem:
                problems.append(f"{doc}:{sn.line}: `{text[:80]}`: {problem}")
    assert not problems, "\n  ".join(problems)


def _old_spellings() -> set[str]:
    """The old spellings the CLI still accepts (sourceseek.cli.OLD_SPELLINGS): a help text or the docs' note on
    spellings may name them."""
    return {old for table in OLD_SPELLINGS.values() for old in table}


def _known_flags() -> set[str]:
    """Every option of a sourceseek command (old spellings included) and of a script in benchmarks/, scripts/,
    examples/."""
    known = {o for _, cmd in _commands() for o in _opts(cmd)} | OTHER_TOOLS_FLAGS | _old_spellings()
    for d in ("benchmarks", "scripts", "examples"):
        for script in (ROOT / d).rglob("*.py"):
            known |= set(re.findall(r"[\"'](--[a-z][a-z0-9-]*)[\"']", script.read_text(encoding="utf-8")))
    return known


def test_flags_named_in_messages_exist():
    """Flags in the package's strings (help, errors' fixes: "write e.g. --start 10,30") are real ones; the
    package's docstrings are left out (they may show placeholders such as ``--name-with-dashes``)."""
    import ast

    known = _known_flags()
    found = set()
    problems = []
    for file in sorted((ROOT / "src" / "sourceseek").rglob("*.py")):
        tree = ast.parse(file.read_text(encoding="utf-8"))
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
                      and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        rel = str(file.relative_to(ROOT))
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Constant) and isinstance(node.value, str)) or id(node) in docstrings:
                continue
            for flag in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", node.value):
                if flag.endswith("-") or flag in known:
                    continue
                if (rel, flag) in KNOWN_STALE_MESSAGES:
                    found.add((rel, flag))
                    continue
                problems.append(f"{rel}:{node.lineno}: {node.value[:80]!r} names {flag}, an option of no command"
                                f"{_closest(flag, known)}")
    problems += [f"{rel}: no longer names {flag}: remove it from KNOWN_STALE_MESSAGES"
                 for rel, flag in sorted(KNOWN_STALE_MESSAGES - found)]
    assert not problems, "\n  ".join(problems)


def test_the_check_catches_a_stale_command(tmp_path):
    """A broken flag, subcommand, value, kind and file, and an old spelling, are each reported with doc, line and
    a hint."""
    md = tmp_path / "x.md"
    md.write_text("Run `sourceseek run --detecter yolo` first.\n\n```bash\n$ sourceseek sweep \\\n"
                  "    examples/sweeps/nope.toml --out d --fast\nsourceseek simulte --out r\n"
                  "sourceseek run --loop papr --degrade harsh,jpeg=50   # comment --bogus\n"
                  "sourceseek train yolo --extra-ms 5\n.venv/bin/sourceseek evaluate --regime bogus@1\n"
                  "sourceseek run --gate-px of --t-final 60\nsourceseek train eca --frames many\n"
                  "sourceseek dataset --out d --quiet\n```\n"
                  "`python -m sourceseek run`, `sourceseek --debug CMD`, `import sourceseek as ss`\n")
    found = [p for sn in snippets(md) for inv in invocations(sn) for p in check_invocation(inv)]
    text = "\n".join(found)
    assert "x.md:1: `sourceseek run --detecter yolo`: `sourceseek run` has no option --detecter; " \
           "did you mean --detector?" in text, text
    assert "x.md:4:" in text and "examples/sweeps/nope.toml is not in the repository" in text, text
    assert "has no subcommand 'simulte'; did you mean simulate?" in text, text
    assert "loop preset 'papr' does not exist; did you mean paper?" in text, text
    assert "--extra-ms is not an option of `sourceseek train yolo`" in text, text
    assert "regime 'bogus@1' is refused" in text, text
    assert "python -m sourceseek" in text, text
    assert "x.md:10: `sourceseek run --gate-px of --t-final 60`: the loop options are refused: loop.gate_px" in text
    assert "x.md:11:" in text and "the CLI refuses it" in text and "'--frames'" in text, text
    assert "--bogus" not in text and "camera model" not in text and "CMD" not in text, text
    assert ("x.md:12: `sourceseek dataset --out d --quiet`: --quiet is the old spelling of --no-progress in "
            "`sourceseek dataset`: write --no-progress") in text, text
    assert len(found) == 10, text


@pytest.mark.parametrize("path", [p for p, _ in _commands()], ids=lambda p: " ".join(p) or "sourceseek")
def test_help_exits_0_and_every_option_has_help(path):
    result = CliRunner().invoke(app, [*path, "--help"])
    assert result.exit_code == 0, f"sourceseek {' '.join(path)} --help exited {result.exit_code}:\n{result.output}"
    assert "Usage" in result.output
    cmd = dict(_commands())[path]
    assert (cmd.help or "").strip(), f"sourceseek {' '.join(path)}: no help text (the command's docstring)"
    bare = [p.name for p in _params(cmd) if not (getattr(p, "help", None) or "").strip()]
    assert not bare, f"sourceseek {' '.join(path)}: parameters without help text: {bare}"


def test_flags_named_in_help_texts_exist():
    """A help text that names a flag (``--out``, ``--models-dir``) names one the CLI has; a doc it names
    (``docs/world.md``) is there."""
    every = {o for _, cmd in _commands() for o in _opts(cmd)} | _old_spellings()
    problems = []
    for path, cmd in _commands():
        texts = [(f"sourceseek {' '.join(path)}", cmd.help or "")]
        texts += [(f"sourceseek {' '.join(path)} {p.opts[0]}", getattr(p, "help", None) or "") for p in _params(cmd)]
        for label, text in texts:
            for flag in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", text):
                if flag not in every:
                    problems.append(f"{label}: help names {flag}{_closest(flag, every)}")
            for doc in re.findall(r"\bdocs/[\w-]+\.md\b", text):
                if not (ROOT / doc).is_file():
                    problems.append(f"{label}: help names {doc}, which is not in the repository")
    assert not problems, "\n  ".join(problems)
