"""The calibration board held in front of the virtual rig: its poses and stereo views, with
the truth (the true rig, the board's true corners) for the checks of a calibration."""

from __future__ import annotations

from probescan.camera.boards import BoardSpec, ChessboardSpec
from probescan.camera.model import StereoRig
from probescan.geometry.transform import RigidTransform
from probescan.sim.boards import (
    PAPER_BOARD,
    BoardView,
    board_poses_handheld,
    board_room,
    render_board_view,
)
from probescan.sim.rig import paper_rig

__all__ = ["PAPER_BOARD", "BoardBench", "BoardView"]


class BoardBench:
    """The virtual paper rig with a board held in front of it in a room.

    Parameters
    ----------
    binning : float
        Camera binning of the paper rig (1: 1600x1200).
    """

    def __init__(self, binning: float = 1.0):
        self.sim_rig = paper_rig(binning=binning)
        self._room = None

    @property
    def true_rig(self) -> StereoRig:
        """The rig the views are rendered with."""
        return self.sim_rig.stereo

    def poses(self, spec: BoardSpec, n: int, seed: int) -> list[RigidTransform]:
        """``n`` hand-held board poses (:func:`~probescan.sim.boards.board_poses_handheld`)."""
        return board_poses_handheld(self.sim_rig, spec, n, seed)

    def light_room(self, *, samples_per_side: int, refine_samples_per_side: int) -> None:
        """Render the room once (each view then traces only what its board changes)."""
        self._room = board_room(self.sim_rig, samples_per_side=samples_per_side,
                                refine_samples_per_side=refine_samples_per_side)  # fmt: skip

    def view(self, spec: ChessboardSpec, T_world_board: RigidTransform, *, seed: int,
             noise_scale: float) -> BoardView:  # fmt: skip
        """Both cameras' images of the board at a pose, with its true corners
        (``p_world_true``, the true left camera's frame... the rig's world)."""
        return render_board_view(self.sim_rig, spec, T_world_board, seed=seed,
                                 noise_scale=noise_scale, room=self._room)  # fmt: skip
