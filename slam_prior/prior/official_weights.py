"""Official Metric3D v2 checkpoints by name (`metric3d-vit-small|large|giant2`).

A name resolves to its published file `metric_depth_vit_{small,large,giant2}_800k.pth`, looked up in this
order: the folders of $SLAM_PRIOR_WEIGHTS (os.pathsep-separated), the current folder, the user's cache
(`$SLAM_PRIOR_HOME/checkpoints`, default `~/.cache/slam_prior/checkpoints`); if it is in none of them it
is downloaded into the cache from the published location (with huggingface_hub when installed, else with
torch.hub's downloader). No checksum of these files is published, so the SHA-256 of a download is written
beside it (`FILE.sha256`) and every later use checks the file against it: a truncated or altered file is
named, not loaded. The loader then checks every key and shape against the network (strict loading).
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

from slam_prior.errors import SlamPriorError

log = logging.getLogger(__name__)

REPOSITORY = "JUGGHM/Metric3D"  # the Hugging Face repository of the released checkpoints
URL = "https://huggingface.co/{repo}/resolve/main/{file}"


@dataclass(frozen=True)
class OfficialCheckpoint:
    file: str
    config: str  # our config name (slam_prior.prior.config.CONFIGS)
    size_mib: int  # about, for messages


OFFICIAL: dict[str, OfficialCheckpoint] = {
    "metric3d-vit-small": OfficialCheckpoint("metric_depth_vit_small_800k.pth", "vit_small", 145),
    "metric3d-vit-large": OfficialCheckpoint("metric_depth_vit_large_800k.pth", "vit_large", 1600),
    "metric3d-vit-giant2": OfficialCheckpoint("metric_depth_vit_giant2_800k.pth", "vit_giant2", 5300),
}


def cache_dir() -> Path:
    """Where downloaded checkpoints are kept."""
    home = os.environ.get("SLAM_PRIOR_HOME")
    return (Path(home) if home else Path.home() / ".cache" / "slam_prior") / "checkpoints"


def search_dirs() -> list[Path]:
    """The folders searched for a checkpoint file, in order (the cache last)."""
    extra = [Path(p) for p in os.environ.get("SLAM_PRIOR_WEIGHTS", "").split(os.pathsep) if p]
    return [*extra, Path.cwd(), cache_dir()]


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _verified(path: Path) -> Path:
    """`path`, after checking it against the SHA-256 recorded at its download (when there is one)."""
    record = path.with_name(path.name + ".sha256")
    if record.is_file() and sha256(path) != record.read_text().split()[0]:
        raise SlamPriorError(
            f"{path}: the file does not match the checksum recorded when it was downloaded ({record}); "
            "delete both and run again to download it anew"
        )
    return path


def _download(spec: OfficialCheckpoint, target: Path) -> None:
    """Fetch the published file into `target`; a partial download never takes its name."""
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        from huggingface_hub import hf_hub_download
    except ImportError:
        import torch.hub

        partial = target.with_name(target.name + ".part")
        torch.hub.download_url_to_file(URL.format(repo=REPOSITORY, file=spec.file), str(partial), progress=True)
        partial.replace(target)
    else:
        hf_hub_download(REPOSITORY, spec.file, local_dir=str(target.parent))  # completes into target
    target.with_name(target.name + ".sha256").write_text(f"{sha256(target)}  {spec.file}\n")


def resolve_official(name: str, download: bool = True) -> tuple[Path, str]:
    """(checkpoint file, our config name) of an official checkpoint name; downloads it when allowed."""
    if name not in OFFICIAL:
        raise SlamPriorError(f"no official checkpoint named {name!r}; choose one of {', '.join(sorted(OFFICIAL))}")
    spec = OFFICIAL[name]
    for folder in search_dirs():
        if (folder / spec.file).is_file():
            return _verified(folder / spec.file), spec.config
    target = cache_dir() / spec.file
    where = f"put {spec.file} (about {spec.size_mib} MiB, from huggingface.co/{REPOSITORY}) into {cache_dir()}"
    if not download:
        raise SlamPriorError(f"{name}: {spec.file} is not on this machine; {where}")
    log.info("%s: downloading %s (about %d MiB) into %s", name, spec.file, spec.size_mib, target.parent)
    try:
        _download(spec, target)
    except Exception as exc:  # any failure of the network or the hub client: say what to do instead
        raise SlamPriorError(f"{name}: cannot download {spec.file} ({type(exc).__name__}); {where}") from None
    return _verified(target), spec.config
