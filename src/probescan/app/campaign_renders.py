"""The tracking campaign's renders kept on disk, so a changed detector is scored again on
the very same images in minutes instead of rendering them again for an hour.

A folder holds the renders of one campaign: the acquisitions (``pose0000.npz``: both
images and their truth) and the clutter-only frames (``room0003_clutter07.npz``), with
``campaign.json`` saying which campaign (poses, seed, binning, realism, the flag model)
and which simulator made them (a hash of the source of :mod:`probescan.sim`, of the
flag's artwork, layout and model modules, and of the code words printed). A folder
made by another campaign or another simulator is refused with a message, never mixed in.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import probescan
from probescan.errors import InputError
from probescan.flag.codes import FACE_IDS, face_code
from probescan.geometry.transform import RigidTransform
from probescan.io.files import read_text, write_atomic, write_text_atomic

MANIFEST = "campaign.json"

_SIMULATOR_SOURCES = ("sim", "flag/artwork.py", "flag/layout.py", "flag/model.py")
"""What makes the renders (relative to the package): a change here makes old renders stale.
Of the bar's code (flag/codes.py, which also holds the detector's decoding) only the
code words printed count (:func:`simulator_hash`)."""


@dataclass(frozen=True)
class CampaignView:
    """One acquisition as the campaign scores it: both images and their truth.

    Parameters
    ----------
    left, right : ndarray of shape (H, W), uint8
    face_ids : tuple of int
        The faces in the order of the arrays below.
    grid_ij : ndarray of shape (M, 2), int
    q_px : ndarray of shape (2, 7, M, 2), pixels
        True image points of every corner in the left (0) and right (1) image.
    visible : ndarray of shape (2, 7, M), bool
    T_world_flag : RigidTransform
        The true flag pose (mid-exposure).
    """

    left: np.ndarray
    right: np.ndarray
    face_ids: tuple[int, ...]
    grid_ij: np.ndarray
    q_px: np.ndarray
    visible: np.ndarray
    T_world_flag: RigidTransform

    def image(self, which: int) -> np.ndarray:
        return self.left if which == 0 else self.right

    @classmethod
    def of(cls, view: Any) -> CampaignView:
        """From a :class:`probescan.sim.flag.FlagView`."""
        return cls(
            view.left,
            view.right,
            tuple(view.face_ids),
            view.grid_ij,
            view.q_px,
            view.visible,
            view.T_world_flag,
        )


def simulator_hash() -> str:
    """SHA-256 (first 16 hex digits) of the simulator's source files and the code words
    printed on the faces."""
    root = Path(probescan.__file__).parent
    digest = hashlib.sha256()
    digest.update(np.stack([face_code(k) for k in FACE_IDS]).tobytes())
    for rel in _SIMULATOR_SOURCES:
        path = root / rel
        for f in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(f.relative_to(root).as_posix().encode())
            digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


class CampaignRenders:
    """A folder of one campaign's renders (created, or checked when it exists).

    Parameters
    ----------
    folder : path
    campaign : dict
        What makes the renders (poses, seed, binning, realism, flag model); the simulator's
        hash is added.

    Raises
    ------
    InputError
        The folder cannot be made, or holds the renders of another campaign or simulator.
    """

    def __init__(self, folder: str | os.PathLike, campaign: dict[str, Any]) -> None:
        self.folder = Path(folder)
        self.campaign = {**campaign, "simulator": simulator_hash()}
        manifest = self.folder / MANIFEST
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(str(self.folder), f"cannot make the folder ({exc.strerror})") from None
        if manifest.exists():
            try:
                kept = json.loads(read_text(manifest))
            except json.JSONDecodeError:
                raise InputError(str(manifest), "not JSON: not a campaign's renders") from None
            differ = sorted(k for k in self.campaign if kept.get(k) != self.campaign[k])
            if differ:
                raise InputError(
                    str(self.folder),
                    "holds the renders of another campaign or simulator (differs in "
                    f"{', '.join(differ)}): use an empty folder",
                )
        else:
            write_text_atomic(manifest, json.dumps(self.campaign, indent=2) + "\n")

    def _view_path(self, index: int) -> Path:
        return self.folder / f"pose{index:04d}.npz"

    def _clutter_path(self, room_seed: int, m: int) -> Path:
        return self.folder / f"room{room_seed:04d}_clutter{m:02d}.npz"

    def load_view(self, index: int) -> CampaignView | None:
        """Acquisition ``index`` when it was rendered before, else None."""
        data = self._load(self._view_path(index))
        if data is None:
            return None
        return CampaignView(
            data["left"],
            data["right"],
            tuple(int(i) for i in data["face_ids"]),
            data["grid_ij"],
            data["q_px"],
            data["visible"],
            RigidTransform(data["R"], data["t"], dst="world", src="flag"),
        )

    def save_view(self, index: int, view: CampaignView) -> None:
        T = view.T_world_flag
        self._save(
            self._view_path(index),
            left=view.left,
            right=view.right,
            face_ids=np.asarray(view.face_ids),
            grid_ij=view.grid_ij,
            q_px=view.q_px,
            visible=view.visible,
            R=T.R,
            t=T.t,
        )

    def load_clutter(self, room_seed: int, m: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Clutter-only frame ``m`` of the room (left, right) when rendered before."""
        data = self._load(self._clutter_path(room_seed, m))
        return None if data is None else (data["left"], data["right"])

    def save_clutter(self, room_seed: int, m: int, left: np.ndarray, right: np.ndarray) -> None:
        self._save(self._clutter_path(room_seed, m), left=left, right=right)

    @staticmethod
    def _load(path: Path) -> dict[str, np.ndarray] | None:
        if not path.exists():
            return None
        try:
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise InputError(str(path), f"not a readable render ({exc}): delete it") from None

    @staticmethod
    def _save(path: Path, **arrays: np.ndarray) -> None:
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        write_atomic(path, lambda file: file.write(buffer.getvalue()))
