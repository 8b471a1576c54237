"""Trained checkpoints shipped with the package, loadable by name (``--checkpoint sdd``)."""

from __future__ import annotations

from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent


def shipped() -> list[str]:
    return sorted(p.stem for p in WEIGHTS_DIR.glob("*.safetensors"))


def resolve_checkpoint(name_or_path: str) -> Path:
    """A checkpoint file: an existing path, or the name of a shipped model (e.g. ``sdd``)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    if path.is_dir() and (path / "best.safetensors").is_file():
        return path / "best.safetensors"
    named = WEIGHTS_DIR / f"{name_or_path}.safetensors"
    if named.is_file():
        return named
    names = ", ".join(shipped()) or "none yet"
    raise FileNotFoundError(f"checkpoint {name_or_path!r} is neither a file nor a shipped model (shipped: {names})")
