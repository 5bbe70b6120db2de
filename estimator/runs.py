"""What a ``masslift train`` run folder holds, and how a ``--run`` or ``estimator:`` argument
resolves to one checkpoint file. Torch-free, so that an env can check the path of an
estimator prior before any model is loaded."""

from __future__ import annotations

from pathlib import Path

# Written by ``masslift train``: final.pt at the end, checkpoint.pt while it runs (for resuming).
CHECKPOINT_NAMES = ("final.pt", "checkpoint.pt")


def resolve_checkpoint(path: str | Path, name: str | None = None) -> Path:
    """``path`` if it is a file; else the run folder's ``name``, or by default its final (else
    latest) checkpoint. FileNotFoundError names the folder and what it lacks."""
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        names = (name,) if name else CHECKPOINT_NAMES
        for candidate in names:
            if (path / candidate).is_file():
                return path / candidate
        raise FileNotFoundError(f"{path}: run folder has no {' or '.join(names)}")
    raise FileNotFoundError(f"{path}: estimator checkpoint or run folder not found")
