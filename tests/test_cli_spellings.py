"""One spelling per idea across the CLI's commands, old spellings still accepted (sourceseek.cli.OLD_SPELLINGS;
docs/reliability.md, "CLI spellings"). Fast: nothing is run, the library functions the commands call are replaced.

For each old spelling: it parses to the same call as its canonical flag (and to a different one than leaving it
out, so the meaning is checked too), prints one notice on stderr naming the canonical flag (the canonical one
prints none), and is no option name of its own in --help, where the canonical flag's help names it. Value forms:
--camera-rate takes the same text on run, reproduce and sweep through the one parser; train's --tracked-score
takes evaluate's "off". A long flag takes one kind of value on every command that has it.
"""

from __future__ import annotations

import pytest
import typer
from typer.testing import CliRunner

from sourceseek import cli
from sourceseek.cli import OLD_SPELLINGS, app

ROOT_CMD = typer.main.get_command(app)
CASES = [(cmd, old, new) for cmd, table in OLD_SPELLINGS.items() for old, new in table.items()]
STOPPED = 97  # the exit code of a command stopped where it calls the library (see _capture)
REQUIRED = {"dataset": ["--out", "d"], "evaluate": ["--out", "e"]}  # what a command needs to parse at all
# A long flag whose value differs in kind between commands, with the reason; an entry that no longer differs fails.
KNOWN_DIFFERENT = {
    "--eca": "calibrate's --eca/--no-eca switches the scene ECA's retraining on or off; run's and evaluate's "
             "--eca name the ECA variant (shipped, tracked, a file): two ideas, not two spellings",
}


def _notices(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("note: ")]


def _option(cmd_name: str, flag: str):
    cmd = ROOT_CMD.commands[cmd_name]
    return next(p for p in cmd.get_params(cmd.context_class(cmd))
                if p.param_type_name == "option" and flag in (*p.opts, *p.secondary_opts))


def _words(cmd_name: str, flag: str) -> list[str]:
    """``flag`` as a user writes it: with a value where its option takes one."""
    canonical = OLD_SPELLINGS[cmd_name].get(flag, flag)
    return [flag] if _option(cmd_name, canonical).is_flag else [flag, "grassland"]


def _opposite(cmd_name: str, flag: str) -> list[str]:
    """The other half of a canonical --x/--no-x pair (given first, the flag must override it); [] for a value."""
    p = _option(cmd_name, flag)
    if not p.is_flag or not p.secondary_opts:
        return []
    return [p.secondary_opts[0] if flag in p.opts else p.opts[0]]


def _parsed(cmd_name: str, words: list[str]) -> dict:
    cmd = ROOT_CMD.commands[cmd_name]
    return dict(cmd.make_context(cmd_name, [*REQUIRED.get(cmd_name, []), *words]).params)


@pytest.mark.parametrize("cmd_name,old,new", CASES, ids=[f"{c} {o}" for c, o, _ in CASES])
def test_an_old_spelling_parses_as_its_canonical_flag(cmd_name, old, new, capsys):
    assert cmd_name in ROOT_CMD.commands, f"OLD_SPELLINGS names no command {cmd_name!r}"
    assert _option(cmd_name, new) is not None
    before = _opposite(cmd_name, new)  # so that the flag's meaning is seen even where it is the default
    via_new = _parsed(cmd_name, before + _words(cmd_name, new))
    assert _notices(capsys.readouterr().err) == [], f"{new} is canonical: no notice"
    via_old = _parsed(cmd_name, before + _words(cmd_name, old))
    assert via_old == via_new, f"sourceseek {cmd_name}: {old} does not parse as {new}"
    assert via_old != _parsed(cmd_name, before), f"sourceseek {cmd_name} {old}: it changes nothing"
    assert _notices(capsys.readouterr().err) == [
        f"note: {old} is the old spelling of {new}; it still works, but write {new}"]


@pytest.mark.parametrize("cmd_name,old,new", CASES, ids=[f"{c} {o}" for c, o, _ in CASES])
def test_an_old_spelling_is_marked_not_listed_in_help(cmd_name, old, new):
    cmd = ROOT_CMD.commands[cmd_name]
    names = {o for p in cmd.get_params(cmd.context_class(cmd)) if p.param_type_name == "option"
             for o in (*p.opts, *p.secondary_opts)}
    assert old not in names, f"sourceseek {cmd_name}: {old} is listed as an option of its own"
    assert f"{old}: old spelling of {new}" in (_option(cmd_name, new).help or "")
    r = CliRunner().invoke(app, [cmd_name, "--help"])
    assert r.exit_code == 0 and new in r.stdout, r.output


def test_an_old_spelling_given_twice_gives_one_notice_and_values_are_not_renamed(capsys):
    params = _parsed("evaluate", ["--background", "grassland", "--background", "ocean1"])
    assert params["background"] == ["grassland", "ocean1"]
    assert len(_notices(capsys.readouterr().err)) == 1
    params = _parsed("dataset", ["--scenario", "--quiet"])  # a value that looks like an old spelling stays a value
    assert str(params["scenario"]) == "--quiet" and params["progress"] is True
    assert _notices(capsys.readouterr().err) == []


def _capture(monkeypatch, module: str, name: str):
    """Replace ``module.name`` by a recorder that ends the command with exit code STOPPED (SystemExit: no
    command's except clause takes it, while typer.Exit is a RuntimeError the commands report)."""
    import importlib

    calls = []

    def fake(*args, **kwargs):
        calls.append((args, kwargs))
        raise SystemExit(STOPPED)

    monkeypatch.setattr(importlib.import_module(module), name, fake)
    return calls


def _call(monkeypatch, module, name, args):
    calls = _capture(monkeypatch, module, name)
    r = CliRunner().invoke(app, args)
    assert r.exit_code == STOPPED and len(calls) == 1, r.output
    return calls[0], r.stderr


@pytest.mark.parametrize("old,new", [(["--quiet"], ["--no-progress"])])
def test_dataset_quiet_is_no_progress(monkeypatch, tmp_path, old, new):
    base = ["dataset", "--out", str(tmp_path / "d"), "--n", "4"]
    (a, kw_new), err_new = _call(monkeypatch, "sourceseek.world.dataset", "export_dataset", base + new)
    (_, kw_old), err_old = _call(monkeypatch, "sourceseek.world.dataset", "export_dataset", base + old)
    assert kw_old == kw_new and kw_new["progress"] is False
    assert not _notices(err_new) and _notices(err_old) == [
        "note: --quiet is the old spelling of --no-progress; it still works, but write --no-progress"]


@pytest.mark.parametrize("old,new", [(["--no-animations"], ["--no-animation"]), (["--animations"], ["--animation"])])
def test_reproduce_animations_is_animation(monkeypatch, tmp_path, old, new):
    base = ["reproduce", "--out", str(tmp_path / "r"), "--backgrounds", "grassland"]
    (_, kw_new), err_new = _call(monkeypatch, "sourceseek.experiments.reproduce", "reproduce", base + new)
    (_, kw_old), err_old = _call(monkeypatch, "sourceseek.experiments.reproduce", "reproduce", base + old)
    assert kw_old["config"] == kw_new["config"]
    assert kw_new["config"].animations is (new == ["--animation"])
    assert not _notices(err_new) and len(_notices(err_old)) == 1 and new[0] in err_old


def test_evaluate_background_is_backgrounds(monkeypatch, tmp_path):
    base = ["evaluate", "--out", str(tmp_path / "e"), "--frames", "2"]
    configs = []
    for words in (["--background", "grassland", "--background", "ocean1"], ["--backgrounds", "grassland,ocean1"],
                  ["-b", "grassland", "-b", "ocean1"], ["--backgrounds", "grassland", "--backgrounds", "ocean1"]):
        (args, _), err = _call(monkeypatch, "sourceseek.perception.evaluate", "run_evaluation", base + words)
        configs.append(args[0])
        assert len(_notices(err)) == (1 if words[0] == "--background" else 0), err
    assert all(c == configs[0] for c in configs) and configs[0].backgrounds == ("grassland", "ocean1")


def test_calibrate_background_is_backgrounds(monkeypatch, tmp_path):
    calls = []
    for words in (["--background", "grassland"], ["--backgrounds", "grassland"], ["-b", "grassland"]):
        (_, kw), err = _call(monkeypatch, "sourceseek.perception.calibration", "calibrate_scene_threshold",
                             ["calibrate", "--out", str(tmp_path / "m"), *words])
        calls.append(kw)
        assert len(_notices(err)) == (1 if words[0] == "--background" else 0), err
    assert all(kw == calls[0] for kw in calls) and calls[0]["backgrounds"] == ["grassland"]


# ------------------------------------------------------------------------------------------ value forms
@pytest.mark.parametrize("text,hz", [("20", 20.0), ("20.0", 20.0), ("2e1", 20.0), ("0", 0.0)])
def test_camera_rate_takes_the_same_text_on_run_reproduce_and_sweep(monkeypatch, tmp_path, text, hz):
    (_, kw), _ = _call(monkeypatch, "sourceseek.experiments.sweep_spec", "spec_from_flags",
                       ["sweep", "--out", str(tmp_path / "s"), "--starts", "2", "--camera-rate", text])
    assert kw["camera_rate_hz"] == hz
    (_, kw), _ = _call(monkeypatch, "sourceseek.experiments.reproduce", "reproduce",
                       ["reproduce", "--out", str(tmp_path / "r"), "--camera-rate", text])
    assert kw["config"].camera_rate_hz == hz
    (_, kw), _ = _call(monkeypatch, "sourceseek.closedloop.camera", "run_closed_loop",
                       ["run", "--out", str(tmp_path / "o"), "--camera-rate", text])
    assert kw["options"].camera_rate_hz == hz


@pytest.mark.parametrize("text", ["fast", "-5", "inf"])
def test_a_bad_camera_rate_is_refused_alike_on_run_and_sweep(tmp_path, text):
    said = []
    for cmd in ("run", "sweep"):
        r = CliRunner().invoke(app, [cmd, "--out", str(tmp_path / cmd), "--camera-rate", text])
        assert r.exit_code == 2, r.output
        said.append(r.stderr.strip())
    assert said[0] == said[1] and "loop.camera_rate_hz (--camera-rate)" in said[0], said
    assert not (tmp_path / "run").exists() and not (tmp_path / "sweep").exists()


def test_train_tracked_score_takes_off_as_evaluate_does(monkeypatch, tmp_path):
    base = ["train", "eca", "--out", str(tmp_path / "t")]
    (_, off), _ = _call(monkeypatch, "sourceseek.perception.train_options", "build_options",
                        base + ["--tracked-score", "off"])
    (_, none), _ = _call(monkeypatch, "sourceseek.perception.train_options", "build_options", base)
    assert off == none and "rule" not in off
    (_, half), _ = _call(monkeypatch, "sourceseek.perception.train_options", "build_options",
                         base + ["--tracked-score", "0.5"])
    assert half["rule"].tracked_score == 0.5
    r = CliRunner().invoke(app, [*base, "--tracked-score", "often"])
    assert r.exit_code == 2 and "tracked_score" in r.stderr, r.output


def test_a_flag_takes_one_kind_of_value_on_every_command():
    """``--camera-rate`` text on run but a number on sweep was such a case: the same flag, two value forms."""
    kinds: dict[str, dict[tuple, list[str]]] = {}
    for name, cmd in ROOT_CMD.commands.items():
        ctx = cmd.context_class(cmd)
        for p in cmd.get_params(ctx):
            if p.param_type_name != "option":
                continue
            kind = (str(p.bare_type()), bool(p.multiple), bool(p.is_flag))
            for o in (*p.opts, *p.secondary_opts):
                if o.startswith("--"):
                    kinds.setdefault(o, {}).setdefault(kind, []).append(name)
    mixed = {flag: by_kind for flag, by_kind in kinds.items() if len(by_kind) > 1}
    problems = [f"{flag}: " + "; ".join(f"{'/'.join(map(str, k))} on {', '.join(c)}" for k, c in by_kind.items())
                for flag, by_kind in sorted(mixed.items()) if flag not in KNOWN_DIFFERENT]
    problems += [f"{flag} no longer differs between commands: remove it from KNOWN_DIFFERENT"
                 for flag in sorted(set(KNOWN_DIFFERENT) - set(mixed))]
    assert not problems, "\n  ".join(problems)


def test_the_one_parser_of_a_camera_rate_and_a_score():
    assert cli._rate("50") == 50.0 and cli._rate(None) is None
    assert cli._cli_score("Off") is None and cli._cli_score(" none ") is None and cli._cli_score("0.3") == 0.3
    assert cli._cli_score("often") == "often"  # left for the library, which names the field
