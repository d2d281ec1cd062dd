"""Board specs and printable images: geometry of the printed corners, YAML round trip, errors."""

import numpy as np
import pytest

from calibration.boards import BoardSpec, board_image, load_board, save_board
from calibration.detect import DetectSettings, detect_corners
from reflectance6d.cli import main
from reflectance6d.errors import ConfigError


@pytest.mark.parametrize("kind", ["charuco", "chessboard"])
def test_printed_corners_sit_where_the_board_frame_says(kind):
    board = BoardSpec(kind=kind, squares_x=7, squares_y=6, square_m=0.03, marker_m=0.022).with_image(px_per_square=60, margin_px=30)
    img = board_image(board).astype(np.float32) / 255.0
    assert img.shape == board.image_size()
    obs = detect_corners(img, board, settings=DetectSettings(subpix_window=5))
    ok = obs[..., 2] > 0
    assert ok.all(), f"only {ok.sum()} of {ok.size} corners found in the printable image"
    expect = board.image_px_from_board(board.object_points()[..., :2])
    err = np.abs(obs[..., :2] - expect)
    assert err.max() < 0.05, err.max()
    # the inverse mapping
    assert np.allclose(board.board_from_image_px(expect), board.object_points()[..., :2])


def test_spec_round_trip_and_print_scale(tmp_path):
    board = BoardSpec(squares_x=12, squares_y=9, square_m=0.02, marker_m=0.015, dictionary="DICT_4X4_100")
    p = save_board(tmp_path / "b.yaml", board)
    back = load_board(p)
    assert back == board
    assert back.object_points().shape == (8, 11, 3)
    assert np.isclose(back.print_dpi(), 100 / (0.02 / 0.0254))


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"kind": "dots"}, "kind"),
        ({"marker_m": 0.05}, "marker_m"),
        ({"dictionary": "DICT_NOPE"}, "dictionary"),
        ({"squares_x": 40, "squares_y": 40, "dictionary": "DICT_4X4_50"}, "markers"),
        ({"squares_x": 2}, "squares_x"),
    ],
)
def test_bad_specs_are_refused_with_the_value(kwargs, word):
    with pytest.raises(ConfigError, match=word):
        BoardSpec(**kwargs)


def test_unknown_key_in_spec_file(tmp_path):
    (tmp_path / "b.yaml").write_text("kind: charuco\nsquare_mm: 30\n")
    with pytest.raises(ConfigError, match="square_mm"):
        load_board(tmp_path / "b.yaml")


def test_cli_board_writes_image_and_spec(tmp_path, capsys):
    rc = main(["calibrate", "board", "--squares", "8x6", "--square-m", "0.04", "--px-per-square", "80", "--margin-px", "20",
               "--out", str(tmp_path / "board.png")])
    assert rc == 0
    board = load_board(tmp_path / "board.yaml")
    assert (board.squares_x, board.squares_y, board.square_m) == (8, 6, 0.04)
    assert np.isclose(board.marker_m, 0.03)
    from reflectance6d.images import read_image

    img = read_image(tmp_path / "board.png")
    assert img.shape[:2] == (6 * 80 + 40, 8 * 80 + 40)
    out = capsys.readouterr().out
    assert "dpi" in out and "7x5 inner corners" in out
