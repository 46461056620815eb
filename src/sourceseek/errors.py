"""The library's errors: one base, :class:`SourceseekError`, for everything a user can cause.

Every error a user can provoke with bad input or a bad environment (a wrong scenario value, a
missing model file, an output folder that cannot be used, a limit that would exhaust the machine,
an interrupted run) is a :class:`SourceseekError`. The command line catches this base (and
:class:`OSError`) around every command and prints the message as plain text, without a traceback
(``sourceseek --debug ...`` shows it). Anything else reaching the command line is a bug.

The library names **fields**, never command-line flags: ``loop.gate_px``, ``sim.dt``,
``map.width``, ``out``. Only :mod:`sourceseek.cli` maps a field to the flag of the command that
was run (``loop.gate_px`` -> ``--gate-px``), so the same error reads right from Python, from a
scenario TOML and from the shell.

Hierarchy::

    SourceseekError
    ├── ConfigError(field, problem, fix)        also a ValueError; ScenarioError is this class
    │   └── LimitError(field, problem, fix)     a size/step/memory/thread budget exceeded
    ├── ModelFileError(path, problem, fix)      a model file or models folder that cannot be used
    ├── OutputFolderError(path, problem, fix)   --out cannot be claimed or written
    └── RunInterrupted(message, finished, resume)  Ctrl-C / SIGTERM stopped a run cleanly
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

__all__ = ["SourceseekError", "ConfigError", "LimitError", "ModelFileError", "OutputFolderError",
           "RunInterrupted"]


class SourceseekError(Exception):
    """Base of every error a user can cause. ``field`` (or None) names what to change and
    ``fix`` says how; ``str(error)`` is the full one-line message."""

    field: str | None = None
    problem: str = ""
    fix: str | None = None

    def __init__(self, problem: str = "", *, field: str | None = None, fix: str | None = None):
        self.problem = str(problem)
        self.field = field
        self.fix = fix
        super().__init__(self.message())

    def message(self, label: str | None = None) -> str:
        """The message, with the field shown as ``label`` (the CLI passes e.g. ``"loop.gate_px (--gate-px)"``)."""
        head = label or self.field
        text = f"{head}: {self.problem}" if head else self.problem
        return f"{text}. Fix: {self.fix}" if self.fix else text

    def __str__(self) -> str:
        return self.message()


class ConfigError(SourceseekError, ValueError):
    """An invalid option or scenario value. ``field`` is its name (``section.key`` for a scenario
    value, the keyword for a function option), ``problem`` what is wrong, ``fix`` what to write."""

    def __init__(self, field: str, problem: str, fix: str):
        self.field = str(field)
        self.problem = str(problem)
        self.fix = str(fix)
        Exception.__init__(self, self.message())

    @property
    def field_name(self) -> str:  # the name ScenarioError has always used
        return self.field

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.field, self.problem, self.fix))

    def __str__(self) -> str:
        return self.message()


class LimitError(ConfigError):
    """A value that would exceed a budget (pixels, integration steps, memory, threads). The message
    states the number that was asked for and the limit."""


class _PathError(SourceseekError):
    """An error about one file or folder, ``path``; the message starts with the path."""

    default_field = "path"

    def __init__(self, path: str | Path, problem: str | None = None, fix: str | None = None, *,
                 field: str | None = None):
        if problem is None:  # the message-only form, ModelFileError("model file X not found. ...")
            self.path, self.field, self.problem, self.fix = None, None, str(path), None
        else:
            self.path = Path(path)
            self.field = field or self.default_field
            self.problem = f"{path}: {problem}"
            self.fix = fix
        Exception.__init__(self, self.message())

    def __reduce__(self):
        return (_rebuild, (type(self), self.__dict__))

    def __str__(self) -> str:
        return self.message()


class ModelFileError(_PathError, RuntimeError):
    """A model file or models folder that cannot be used (missing, not a file, wrong format, wrong
    input size). ``path`` is the file or folder; ``field`` defaults to ``models_dir``."""

    default_field = "models_dir"


class OutputFolderError(_PathError, OSError):
    """The output folder (``out``) cannot be claimed or written: it is a file, read-only, held by
    another run, or holds results the run would mix with its own."""

    default_field = "out"


class RunInterrupted(SourceseekError):
    """A run stopped by Ctrl-C or SIGTERM after cancelling its queued work and stopping its
    workers. ``finished`` names the parts that completed (they are kept and reused by a rerun);
    ``resume`` is the command or call that continues."""

    def __init__(self, problem: str, *, finished: Sequence[str] = (), resume: str | None = None,
                 signal_name: str = "SIGINT"):
        self.field = None
        self.problem = problem
        self.finished = list(finished)
        self.resume = resume
        self.signal_name = signal_name
        self.fix = f"to resume, run again: {resume}" if resume else None
        Exception.__init__(self, self.message())

    def __reduce__(self):
        return (_rebuild, (type(self), self.__dict__))

    def __str__(self) -> str:
        return self.message()


def _rebuild(cls, state):
    obj = cls.__new__(cls)
    obj.__dict__.update(state)
    Exception.__init__(obj, obj.message())
    return obj
