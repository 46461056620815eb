"""The ``sourceseek`` command line. Thin: each command parses options and calls the library.

Each command imports its implementation lazily so that ``sourceseek --help`` is fast and
commands that need only the runtime install never import torch.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Perception-in-the-loop source seeking with a hybrid extremum-seeking controller.")


def _fail(exc: Exception) -> None:
    from rich.console import Console

    Console(stderr=True).print(f"[bold red]error:[/] {exc}")
    raise typer.Exit(code=2)


# ---- commands are registered below by section; keep each one thin ----

# <<< control commands (simulate) >>>
# <<< end control >>>

# <<< world commands (dataset, backgrounds) >>>
# <<< end world >>>

# <<< perception commands (train, evaluate, export) >>>
@app.command("evaluate")
def evaluate_cmd(
    out: Path = typer.Option(..., "--out", help="Folder for table1.md, table1.json, per_frame.csv, the plot."),
    background: Optional[List[str]] = typer.Option(None, "--background", help="Shipped name or image file "
                                                   "(repeatable; default: the paper's four backgrounds)."),
    occlusion: str = typer.Option("both", "--occlusion", help="none | on | both (test-time occlusion bubbles)."),
    frames: int = typer.Option(200, "--frames", help="Frames per background and occlusion setting."),
    models_dir: Optional[Path] = typer.Option(None, "--models-dir", help="Folder with yolo/rtdetr/eca.onnx "
                                              "(default: the shipped models)."),
    threads: int = typer.Option(1, "--threads", help="onnxruntime threads per model."),
    batch: int = typer.Option(16, "--batch", help="Batch size for the throughput measurement (0: skip)."),
    seed: int = typer.Option(20261213, "--seed", help="Test-set seed."),
    no_resume: bool = typer.Option(False, "--no-resume", help="Recompute cached conditions."),
) -> None:
    """Table 1: RMSE (px) and ms/frame of YOLOv10, RT-DETR and the hybrid, per background, +/- occlusion."""
    from rich.console import Console

    from sourceseek.perception.eca import PAPER_BACKGROUNDS
    from sourceseek.perception.evaluate import EvalConfig, run_evaluation

    console = Console()
    try:
        cfg = EvalConfig(backgrounds=tuple(background) if background else PAPER_BACKGROUNDS, occlusion=occlusion,
                         n_frames=frames, seed=seed, threads=threads,
                         models_dir=str(models_dir) if models_dir else None, batch_size=batch)
        run_evaluation(cfg, out=out, resume=not no_resume, log=console.print)
    except (ValueError, RuntimeError, FileNotFoundError) as exc:
        _fail(exc)
    console.print((out / "table1.md").read_text(encoding="utf-8").split("## Per condition")[0])


# <<< end perception >>>

# <<< closedloop commands (run, reproduce) >>>
# <<< end closedloop >>>


def main() -> None:  # console-script entry point
    app()


if __name__ == "__main__":
    sys.exit(main())
