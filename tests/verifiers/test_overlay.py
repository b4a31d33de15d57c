import numpy as np

from etts.verifiers.overlay import (
    draw_visual_prompt,
    gradient_color,
    has_visual_prompt,
    parse_boxes,
    parse_points,
)


def _blank(size=128):
    return np.zeros((size, size, 3), np.uint8)


def test_gradient_is_blue_to_red():
    assert gradient_color(0.0) == (0, 0, 255)
    assert gradient_color(1.0) == (255, 0, 0)
    r, g, b = gradient_color(0.5)
    assert abs(r - b) <= 1 and g == 0


def test_points_scaled_from_256_and_coloured_by_time():
    img = _blank(128)
    out = draw_visual_prompt(img, {"points": [[32, 32], [128, 128], [224, 224]]})
    assert (img == 0).all()  # input untouched
    first, last = out[16, 16].astype(int), out[112, 112].astype(int)  # 256-px coords / 2
    assert first[2] > 200 and first[0] < 50  # blue start
    assert last[0] > 200 and last[2] < 50  # red end
    mid = out[64, 64].astype(int)
    assert mid[0] > 60 and mid[2] > 60  # in between


def test_boxes_outline_the_region():
    out = draw_visual_prompt(_blank(256), {"boxes": {"bowl": [40, 60, 120, 160]}})
    assert out[100, 40].any() and out[60, 80].any()  # left and top edges
    assert not out[100, 80].any()  # interior stays empty


def test_malformed_entries_are_skipped():
    fields = {"boxes": {"a": [1, 2, 3], "b": "x", "c": [10, 10, float("nan"), 20]}, "points": [[1], "ab", [5, 5], None]}
    assert parse_boxes(fields) == []
    assert parse_points(fields) == [[5.0, 5.0]]
    assert not has_visual_prompt({"boxes": "nope", "points": 3})
    out = draw_visual_prompt(_blank(64), fields)
    assert out.shape == (64, 64, 3) and out.any()
    assert has_visual_prompt({"points": [[1, 2]]}) and has_visual_prompt({"boxes": {"a": [0, 0, 5, 5]}})


def test_off_image_points_do_not_crash():
    out = draw_visual_prompt(_blank(32), {"points": [[-100, 5], [1000, 2000]]})
    assert out.shape == (32, 32, 3)
