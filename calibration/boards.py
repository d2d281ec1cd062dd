"""Calibration boards: ChArUco and plain chessboards, their spec files and printable images.

Board frame (``board``): origin at the first inner corner, x along a row of corners
(to the right on the printed image), y down the printed image, z into the board.
Units are metres. Corner ``(i, j)`` (row ``i``, column ``j``) lies at
``(j·square_m, i·square_m, 0)``: exactly ``mrcal.ref_calibration_object(W, H, square_m)``,
so detections fill mrcal's ``(H, W, 3)`` observation grids directly. A ChArUco corner
id ``k`` is ``(i, j) = divmod(k, W)``.

A spec file is YAML (read with ``yaml.safe_load``)::

    kind: charuco            # or chessboard
    squares_x: 10            # squares along x (corners W = squares_x - 1)
    squares_y: 7
    square_m: 0.03
    marker_m: 0.022          # ChArUco only
    dictionary: DICT_5X5_100 # ChArUco only
    image: {px_per_square: 100, margin_px: 50}   # how the printable image was made
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from reflectance6d.errors import ConfigError

__all__ = ["BoardSpec", "BoardImage", "load_board", "save_board", "board_image"]

_KINDS = ("charuco", "chessboard")


@dataclass(frozen=True)
class BoardImage:
    """How a printable image of a board is laid out: pixels per square and white margin."""

    px_per_square: int = 100
    margin_px: int = 50


@dataclass(frozen=True)
class BoardSpec:
    """A planar calibration board. See the module docstring for the frame."""

    kind: str = "charuco"
    squares_x: int = 10
    squares_y: int = 7
    square_m: float = 0.03
    marker_m: float = 0.022
    dictionary: str = "DICT_5X5_100"
    image: BoardImage = field(default_factory=BoardImage)

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ConfigError(f"board kind {self.kind!r}; expected one of {_KINDS}")
        for name in ("squares_x", "squares_y"):
            v = getattr(self, name)
            if int(v) != v or v < 3:
                raise ConfigError(f"board {name}={v!r}; expected an integer >= 3")
        if not self.square_m > 0:
            raise ConfigError(f"board square_m={self.square_m!r}; expected a positive length in metres")
        if self.kind == "charuco":
            if not 0 < self.marker_m < self.square_m:
                raise ConfigError(f"board marker_m={self.marker_m!r}; expected 0 < marker_m < square_m={self.square_m}")
            if not hasattr(cv2.aruco, self.dictionary) or not self.dictionary.startswith("DICT_"):
                raise ConfigError(f"board dictionary {self.dictionary!r} is not an OpenCV ArUco dictionary (e.g. DICT_5X5_100)")
            n_markers = (self.squares_x * self.squares_y) // 2
            capacity = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
            if n_markers > capacity:
                raise ConfigError(f"board needs {n_markers} markers but {self.dictionary} holds {capacity}; choose a larger dictionary")
        if isinstance(self.image, dict):
            object.__setattr__(self, "image", BoardImage(**self.image))

    # -- geometry --------------------------------------------------------------------
    @property
    def corners_w(self) -> int:
        """W: inner corners along x."""
        return self.squares_x - 1

    @property
    def corners_h(self) -> int:
        """H: inner corners along y."""
        return self.squares_y - 1

    @property
    def n_corners(self) -> int:
        return self.corners_w * self.corners_h

    def object_points(self) -> np.ndarray:
        """(H, W, 3) float64 corner positions in the board frame (metres)."""
        import mrcal

        return mrcal.ref_calibration_object(self.corners_w, self.corners_h, self.square_m)

    def opencv_board(self) -> "cv2.aruco.CharucoBoard":
        """The matching ``cv2.aruco.CharucoBoard`` (ChArUco boards only)."""
        if self.kind != "charuco":
            raise ConfigError(f"board kind {self.kind!r} has no ArUco markers")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, d)

    # -- printable image ----------------------------------------------------------------
    def image_size(self) -> tuple[int, int]:
        """(height, width) of the printable image in pixels."""
        pps, m = self.image.px_per_square, self.image.margin_px
        return (self.squares_y * pps + 2 * m, self.squares_x * pps + 2 * m)

    def board_from_image_px(self, uv: np.ndarray) -> np.ndarray:
        """Board-frame (x, y) metres (..., 2) of printable-image pixel coordinates (..., 2).

        Pixel (0, 0) is the centre of the top-left pixel of the image.
        """
        pps, m = self.image.px_per_square, self.image.margin_px
        uv = np.asarray(uv, np.float64)
        return ((uv + 0.5 - m) / pps - 1.0) * self.square_m

    def image_px_from_board(self, xy: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`board_from_image_px`."""
        pps, m = self.image.px_per_square, self.image.margin_px
        xy = np.asarray(xy, np.float64)
        return (xy / self.square_m + 1.0) * pps + m - 0.5

    def print_dpi(self) -> float:
        """Dots per inch at which the image must be printed for squares of ``square_m``."""
        return self.image.px_per_square / (self.square_m / 0.0254)

    def to_dict(self) -> dict:
        d = asdict(self)
        if self.kind == "chessboard":
            d.pop("marker_m")
            d.pop("dictionary")
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "BoardSpec":
        if not isinstance(d, dict):
            raise ConfigError(f"board spec must be a mapping, got {type(d).__name__}")
        known = {"kind", "squares_x", "squares_y", "square_m", "marker_m", "dictionary", "image"}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"board spec has unknown keys {sorted(unknown)}; expected {sorted(known)}")
        d = dict(d)
        if "image" in d:
            img = d["image"]
            if not isinstance(img, dict) or set(img) - {"px_per_square", "margin_px"}:
                raise ConfigError(f"board spec 'image' {img!r}; expected {{px_per_square: int, margin_px: int}}")
            d["image"] = BoardImage(**img)
        return cls(**d)

    def with_image(self, *, px_per_square: int | None = None, margin_px: int | None = None) -> "BoardSpec":
        img = self.image
        return replace(self, image=BoardImage(
            px_per_square=img.px_per_square if px_per_square is None else int(px_per_square),
            margin_px=img.margin_px if margin_px is None else int(margin_px),
        ))


def board_image(board: BoardSpec) -> np.ndarray:
    """The printable image (height, width) uint8: black squares 0, white 255.

    The top-left square is black (as OpenCV draws ChArUco boards); squares start
    ``margin_px`` from the edges and measure ``px_per_square`` pixels.
    """
    pps, m = board.image.px_per_square, board.image.margin_px
    h, w = board.image_size()
    if board.kind == "charuco":
        img = board.opencv_board().generateImage((w, h), marginSize=m, borderBits=1)
        return np.ascontiguousarray(img, np.uint8)
    img = np.full((h, w), 255, np.uint8)
    for i in range(board.squares_y):
        for j in range(board.squares_x):
            if (i + j) % 2 == 0:
                img[m + i * pps : m + (i + 1) * pps, m + j * pps : m + (j + 1) * pps] = 0
    return img


def load_board(path: str | os.PathLike) -> BoardSpec:
    """Read a board spec YAML file (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"board spec {str(path)!r} does not exist (make one with `reflectance6d calibrate board`)")
    with open(path, encoding="utf-8") as f:
        try:
            d = yaml.safe_load(f)
        except yaml.YAMLError as exc:
            raise ConfigError(f"board spec {str(path)!r} is not valid YAML: {exc}") from exc
    try:
        return BoardSpec.from_dict(d)
    except TypeError as exc:
        raise ConfigError(f"board spec {str(path)!r}: {exc}") from exc


def save_board(path: str | os.PathLike, board: BoardSpec) -> Path:
    """Write a board spec YAML file (atomically)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    with open(tmp, "w", encoding="utf-8") as f:
        yaml.safe_dump(board.to_dict(), f, sort_keys=False)
    os.replace(tmp, path)
    return path
