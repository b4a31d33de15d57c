import numpy as np
import pytest
from PIL import Image

from etts.backends.base import (
    ImageTypeError,
    Message,
    as_image,
    check_conversation,
    data_url_to_image,
    image_to_data_url,
    to_openai_messages,
    user,
    yes_no_from_masses,
    yes_no_from_top_logprobs,
)


def test_as_image_accepts_uint8_rgb_and_pil():
    img = np.zeros((4, 5, 3), np.uint8)
    assert as_image(img) is img
    pil = Image.fromarray(np.full((3, 2), 7, np.uint8))  # grayscale PIL -> RGB array
    out = as_image(pil)
    assert out.shape == (3, 2, 3) and out.dtype == np.uint8 and (out == 7).all()


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((4, 4, 3), np.float32), "dtype float32"),
        (np.zeros((4, 4), np.uint8), "shape"),
        (np.zeros((4, 4, 4), np.uint8), "shape"),
        ("frame.png", "got str"),
        ([[0, 0, 0]], "got list"),
        (None, "got NoneType"),
    ],
)
def test_wrong_image_types_raise_clear_errors(bad, match):
    with pytest.raises(ImageTypeError, match=match):
        as_image(bad)
    if not isinstance(bad, str):  # a str part is text
        with pytest.raises(ImageTypeError, match="message 0 part 1"):
            check_conversation([user("text", bad)])


def test_conversation_shape_errors():
    with pytest.raises(TypeError, match="sequence of Message"):
        check_conversation(user("hi"))
    with pytest.raises(TypeError, match="message 0 must be a Message"):
        check_conversation([{"role": "user", "content": "hi"}])
    with pytest.raises(ValueError, match="unknown role"):
        check_conversation([Message("robot", ("hi",))])  # type: ignore[arg-type]


def test_p_yes_from_top_logprobs_sums_variants():
    top = [("yes", np.log(0.3)), (" Yes", np.log(0.1)), ("No", np.log(0.2)), ("maybe", np.log(0.4))]
    r = yes_no_from_top_logprobs(top)
    assert r.ok and r.p_yes == pytest.approx(0.4 / 0.6)
    assert r.yes_mass == pytest.approx(0.4) and r.no_mass == pytest.approx(0.2)


def test_missing_answer_tokens_are_a_recorded_failure():
    r = yes_no_from_top_logprobs([("maybe", -0.1), ("perhaps", -2.0), ("yes", float("nan"))])
    assert not r.ok and r.p_yes == 0.0 and "neither" in r.note
    assert not yes_no_from_masses(0.0, 0.0).ok
    assert yes_no_from_masses(1e-30, 3e-30).p_yes == pytest.approx(0.25)


def test_data_url_round_trip_and_rejections():
    img = np.random.default_rng(0).integers(0, 256, (6, 7, 3), dtype=np.uint8)
    url = image_to_data_url(img)
    assert url.startswith("data:image/png;base64,")
    np.testing.assert_array_equal(data_url_to_image(url), img)
    with pytest.raises(ImageTypeError, match="remote URLs"):
        data_url_to_image("https://example.com/a.png")
    with pytest.raises(ImageTypeError, match="does not decode"):
        data_url_to_image("data:image/png;base64,AAAA")


def test_openai_messages_layout():
    img = np.zeros((2, 2, 3), np.uint8)
    msgs = to_openai_messages([Message("system", ("be brief",)), user("look", img)])
    assert msgs[0] == {"role": "system", "content": [{"type": "text", "text": "be brief"}]}
    assert msgs[1]["content"][0] == {"type": "text", "text": "look"}
    assert msgs[1]["content"][1]["type"] == "image_url"
