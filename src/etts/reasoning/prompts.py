"""The paper's prompts, verbatim (appendix "Prompts Used in the E-TTS" and "Reasoning Verifier").

The LaTeX `\\textbf{...}` of the appendix is written as Markdown `**...**`. Placeholders keep the
paper's names. Images are placed with `IMAGE` markers inside the filled-in text; `split_images`
turns a filled prompt into interleaved text and image slots for a chat message.

Parts the paper leaves unspecified, and what we use (documented in docs/verifiers.md):
`{image_description}` (which images follow and in what order), `{history_context}` (the last K
executed pairs), `{reward_section}` (the action-verifier score) and the few-shot example block
of the spatial prompt (omitted when no examples are configured).
"""

from __future__ import annotations

IMAGE = "<|etts_image|>"
"""Marker for an image slot in a filled-in prompt (never produced by tokenizers or models)."""

# ------------------------------------------------------------ reasoning verifier (textual/multimodal)

REASONING_VERIFIER_PROMPT = """You are an expert robot task supervisor.
Your role is to determine if a robot's thinking process is sound for the current situation.

**Your Task:**
Based on the **Overall Objective**, the **visual progression from historical to current observations**, the **Recent Action History** (if provided), and the **Current Robot's Internal Reasoning**, evaluate: Is the robot's current plan logical, coherent, and does it represent a promising step toward achieving the objective? Consider whether it builds upon or contradicts previous actions.

Answer with only the single word "yes" or "no".

**Overall Objective:**
"{instruction}"

{image_description}
{history_context}

**Current Robot's Internal Reasoning for its Next Action:**
---
{ecot_reasoning_text}
---"""

# ------------------------------------------------------------------------ reasoning verifier (spatial)

SPATIAL_VERIFIER_PROMPT = """You are an expert robot task supervisor. Your role is to determine whether a robot's reasoning is correct for the given task.

**Your Task:**
We draw the robot's reasoning on the image with points and lines. The trajectory visualization uses a blue-to-red color gradient to represent the temporal sequence: blue lines and points indicate the starting position and early stages of the robot's planning, while red lines and points represent the ending position and later stages. The gradient shows the chronological progression of the robot's end-effector path through time. Based on the **Overall Objective** and the current image, examine the **Robot's Reasoning**. Is the reasoning logical, coherent, and a promising step toward achieving the objective? Answer only "yes" or "no".
{examples}
**Overall Objective:**
"{instruction}"

**Current Observation:**
{image_observation}
{history}"""

SPATIAL_EXAMPLES_HEADER = "\n**Below are several examples for reference:**\n"

SPATIAL_EXAMPLE = """
**Example {k}:**
Instruction: {instruction}
Observation: {image}
Answer: {answer}
"""

SPATIAL_HISTORY_HEADER = """
**Recent History (optional):**
For each historical observation and reasoning pair:
"""

SPATIAL_HISTORY_ITEM = """Observation: {image}
Reasoning Trace: {reasoning}
"""

# ----------------------------------------------------------------------------- feedback generation

FEEDBACK_PROMPT = """You are an expert robot task supervisor providing constructive feedback.

**Your Task:**
Analyze the current situation in the image and the robot's reasoning and action.
Provide specific, actionable feedback:
1. What might be problematic with the current approach?
2. What should the robot focus on or prioritize?
3. What specific aspect needs adjustment?
{reward_question}
Provide concise, actionable feedback in 2-3 sentences. Be constructive and specific.

**Overall Objective:**
{instruction}

**Robot's Current Reasoning:**
{reasoning_text}

**Evaluation Score:** {score:.2f}
(Low score indicates potential issues with the current plan)

{reward_section}"""

# Ours: where the history block goes in the feedback prompt (Algorithm 1 gives the advisor H_t;
# the paper's feedback template has no slot for it): right after the objective.
FEEDBACK_OBJECTIVE_END = """**Overall Objective:**
{instruction}
"""

FEEDBACK_REWARD_QUESTION = "4. How can the action quality (reward) be improved?"

# Ours: the paper's template names `{reward_section}` without giving its text.
FEEDBACK_REWARD_SECTION = """**Action Quality (Reward):** {action_score:.2f}
(Score of the proposed action from the learned action verifier; higher is better)
**Robot's Proposed Action:** {action}"""

# The policy-side templates ("Prompts for Sampling with Feedback") live with their reasoning
# formats in `etts.reasoning` (one source of truth per prompt).


def split_images(text: str) -> list[str | None]:
    """Splits a filled prompt at `IMAGE` markers: text pieces with `None` where an image goes."""
    out: list[str | None] = []
    for i, piece in enumerate(text.split(IMAGE)):
        if i:
            out.append(None)
        if piece:
            out.append(piece)
    return out


def sanitize(text: str) -> str:
    """Removes image markers from model-written text before it is put into a prompt."""
    return text.replace(IMAGE, "")
