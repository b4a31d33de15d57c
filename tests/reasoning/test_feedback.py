"""Advisor feedback cleaning."""

from etts.reasoning.feedback import clean_feedback


def test_clean_feedback():
    assert clean_feedback("") is None and clean_feedback(None) is None
    assert clean_feedback("%%% 123 ### !!") is None
    text = "Move left.  The block is there! Then descend. Finally close the gripper."
    assert clean_feedback(text) == "Move left. The block is there! Then descend."
