from etts.reasoning import prompts as P


def test_verbatim_sentences_of_the_paper():
    assert "Answer with only the single word \"yes\" or \"no\"." in P.REASONING_VERIFIER_PROMPT
    assert "Consider whether it builds upon or contradicts previous actions." in P.REASONING_VERIFIER_PROMPT
    assert "**Current Robot's Internal Reasoning for its Next Action:**\n---\n{ecot_reasoning_text}\n---" in (
        P.REASONING_VERIFIER_PROMPT
    )
    assert "blue lines and points indicate the starting position and early stages" in P.SPATIAL_VERIFIER_PROMPT
    assert 'Answer only "yes" or "no".' in P.SPATIAL_VERIFIER_PROMPT
    assert "Provide concise, actionable feedback in 2-3 sentences. Be constructive and specific." in P.FEEDBACK_PROMPT
    assert "(Low score indicates potential issues with the current plan)" in P.FEEDBACK_PROMPT
    assert P.FEEDBACK_REWARD_QUESTION == "4. How can the action quality (reward) be improved?"


def test_placeholders_fill():
    text = P.REASONING_VERIFIER_PROMPT.format(
        instruction="open the drawer", image_description="D", history_context="H", ecot_reasoning_text="R"
    )
    assert '"open the drawer"' in text and "{" not in text
    fb = P.FEEDBACK_PROMPT.format(reward_question="", instruction="i", reasoning_text="r", score=0.123, reward_section="")
    assert "**Evaluation Score:** 0.12" in fb


def test_split_images_and_sanitize():
    assert P.split_images(f"a{P.IMAGE}b{P.IMAGE}") == ["a", None, "b", None]
    assert P.split_images(P.IMAGE) == [None]
    assert P.sanitize(f"x{P.IMAGE}y") == "xy"
