"""The docs name only things that exist: paths, links, config names, `etts` commands, modules.

Every Markdown file of the project (README.md, docs/**) is read for code (inline spans and fenced
blocks) and links. A repository path (`src/...`, `docs/...`, `scripts/...`) must exist; a relative
link must reach a file, and its `#anchor` a heading of that file; a bundled config name
(`experiments/object_oracle`, the config argument of `etts run|config|serve`) must resolve; every
`etts <command>` must be a command whose `--help` succeeds; `python -m MODULE` must be importable.
The bundled configs' comments (and so the descriptions `etts list configs` shows) are read the same
way: a config file they name must resolve from the file, as `include:` does.
So a rename cannot leave the docs behind. Product pages (README.md, docs/*.md) carry no dated
timing, acceptance-criteria list or development history: those belong on docs/experiments/ pages.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import re
import shlex
from functools import cache
from pathlib import Path

import pytest

from etts.cli import COMMANDS, main
from etts.config import BUNDLED_DIR, ConfigError, resolve_config_path

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
PATH_RE = re.compile(r"(?<![\w$/.])(?:src/etts|tests|docs|configs|scripts|benchmarks|\.ci)/[\w./{},*-]*[\w}*]")
GROUP_RE = re.compile(r"^(?:components|strategies|ablations|policies|sweeps|experiments)/\w+(?:\.yaml)?$")
LINK_RE = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
#: commands whose first positional argument is a config
CONFIG_ARG = {"run", "config", "serve"}
#: placeholders, not names: `<config>`, `$DATA/...`, `[CONFIG]`, `RUN/model`, `experiments/NAME`, and the reader's own files (`my.yaml`, `.../my_vla.py`)
PLACEHOLDER = re.compile(r"[<$\[]|\.\.\.|(?:^|/)[A-Z][A-Z_]*(?:/|\.yaml|$)|(?:^|/)my[\w.]*$")


def code_of(text: str) -> list[str]:
    """The fenced blocks (continuation lines joined, one entry per line) and inline code spans."""
    out: list[str] = []
    fences = re.findall(r"^```[^\n]*\n(.*?)^```", text, flags=re.S | re.M)
    for block in fences:
        out += [ln for ln in block.replace("\\\n", " ").splitlines() if ln.strip()]
    prose = re.sub(r"^```[^\n]*\n.*?^```", "", text, flags=re.S | re.M)
    out += [" ".join(span.split()) for span in re.findall(r"`([^`]+)`", prose)]
    return out


def expand(path: str) -> list[str]:
    """`a/{b,c}.py` -> [`a/b.py`, `a/c.py`] (shell brace expansion, one level)."""
    m = re.search(r"\{([^{}]*)\}", path)
    if not m:
        return [path]
    return [x for alt in m.group(1).split(",") for x in expand(path[: m.start()] + alt + path[m.end():])]


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


@cache
def anchors(path: Path) -> set[str]:
    text = path.read_text()
    found = {slug(h) for h in re.findall(r"^#+ (.+)$", text, flags=re.M)}
    return found | set(re.findall(r'<a id="([^"]+)"', text))


_PREFIX = {"$", "nice", "time", "timeout", "env", "exec"}


def etts_commands(line: str) -> list[list[str]]:
    """The argument lists of every `etts ...` invocation in a line of code."""
    out = []
    for part in re.split(r"&&|;|\|", line.replace("\\|", "|")):
        try:
            words = shlex.split(part, comments=True)
        except ValueError:
            words = part.split()
        while words and (words[0] in _PREFIX or re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*|-n|\d+", words[0])):
            words = words[1:]  # a prompt, env assignments, `nice -n 5`, `timeout 600` before the command
        if words[:1] == ["etts"]:
            out.append(words[1:])
    return out


def command_of(args: list[str]) -> tuple[str, list[str]] | None:
    """(command name, its arguments) per `etts.cli.COMMANDS`, or None when unknown."""
    for width in (2, 1):
        name = " ".join(args[:width])
        if len(args) >= width and name in COMMANDS:
            return name, args[width:]
    return None


@cache
def help_ok(name: str) -> bool:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            return main([*name.split(), "--help"]) == 0
        except SystemExit as e:
            return e.code in (0, None)


def config_exists(name: str) -> bool:
    try:
        resolve_config_path(name, ROOT)
    except ConfigError:
        return False
    return True


def link_problems(text: str, doc: Path) -> list[str]:
    found = []
    for target in LINK_RE.findall(text):
        if re.match(r"^[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        dest = (doc.parent / file).resolve() if file else doc
        if not dest.exists():
            found.append(f"link {target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            found.append(f"link {target}: no heading #{anchor} in {dest.name}")
    return found


def problems(doc: Path) -> list[str]:
    """What `doc` names that does not exist."""
    text = doc.read_text()
    return link_problems(text, doc) + code_problems(code_of(text))


def code_problems(lines: list[str]) -> list[str]:
    """What lines of code (commands, paths, config names) name that does not exist."""
    found: list[str] = []
    for line in lines:
        for raw in PATH_RE.findall(line):
            for path in expand(raw):
                if not PLACEHOLDER.search(path) and not any(ROOT.glob(path)):
                    found.append(f"path {path}: does not exist")
        for word in line.split():
            if GROUP_RE.match(word) and not PLACEHOLDER.search(word) and not config_exists(word):
                found.append(f"config {word}: not a bundled config")
        for m in re.finditer(r"python -m ([\w.]+)", line):
            if importlib.util.find_spec(m.group(1)) is None:
                found.append(f"module {m.group(1)}: not importable")
        for args in etts_commands(line):
            if not args or args[0].startswith("-") or PLACEHOLDER.search(args[0]):
                continue
            cmd = command_of(args)
            if cmd is None:
                if args[0] in {k.split()[0] for k in COMMANDS} or re.match(r"^[a-z][a-z-]+$", args[0]):
                    found.append(f"command etts {' '.join(args[:2])}: no such command")
                continue
            name, rest = cmd
            if not help_ok(name):
                found.append(f"command etts {name} --help fails")
            positional = next((a for a in rest if not a.startswith("-")), None)
            if name in CONFIG_ARG and positional and rest[0] == positional and not PLACEHOLDER.search(positional) \
                    and not config_exists(positional):
                found.append(f"config {positional} (etts {name}): not found")
    return found


YAMLS = sorted(BUNDLED_DIR.rglob("*.yaml"))
#: a config file named in a comment: `goal_plus_gate.yaml`, `strategies/etts_goal.yaml`
YAML_NAME_RE = re.compile(r"(?<![\w/.<-])[\w/.-]*\w\.yaml\b")


def comments_of(text: str) -> list[str]:
    """A YAML file's comments, one entry per comment line (a command continued with `\\` joined)."""
    lines = []
    for ln in text.splitlines():
        m = re.search(r"(?:^|\s)#(.*)$", ln)
        if m:
            lines.append(m.group(1).strip())
    return [ln for ln in "\n".join(lines).replace("\\\n", " ").splitlines() if ln]


def yaml_problems(path: Path) -> list[str]:
    """What a bundled config's comments name that does not exist: paths, links, config files
    (relative to the file, as `include:` resolves them), bundled config names and `etts` commands."""
    comments = comments_of(path.read_text())
    found = link_problems("\n".join(comments), ROOT / "README.md")
    for line in comments:
        for name in YAML_NAME_RE.findall(line):
            if PATH_RE.fullmatch(name) or PLACEHOLDER.search(name):
                continue
            try:
                resolve_config_path(name, path.parent)
            except ConfigError:
                found.append(f"config file {name}: not found")
    return found + code_problems(comments)


@pytest.mark.parametrize("config", YAMLS, ids=[str(p.relative_to(BUNDLED_DIR)) for p in YAMLS])
def test_every_path_config_and_command_named_in_a_config_comment_exists(config):
    assert yaml_problems(config) == []


#: a result: a success count (`17/30`), a share (`72 %`) or a paired count (`+6 / −8`)
RESULT_RE = re.compile(r"(?<![\w/.])\d+ ?/ ?\d+(?![\w/])|\d+(?:\.\d+)? ?%|\+\d+ ?/ ?[−-]\d+")


@pytest.mark.parametrize("config", YAMLS, ids=[str(p.relative_to(BUNDLED_DIR)) for p in YAMLS])
def test_config_comments_carry_no_results(config):
    """A measurement belongs on the docs page that has its command and table, not in a preset."""
    assert [c for c in comments_of(config.read_text()) if RESULT_RE.search(c)] == []
    assert RESULT_RE.findall("base 17/30, etts 15/30 (+6 / −8); 72 % of 60") == ["17/30", "15/30", "+6 / −8", "72 %"]


def test_every_path_and_config_named_in_the_config_list_exists():
    from etts.presets import format_list

    assert code_problems(format_list().splitlines()) == []


def test_the_yaml_checker_reads_comments_only(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "# Measured: docs/nowhere.md; the arms of `missing_gate.yaml` and strategies/etts_goal.yaml\n"
        "#   etts run experiments/nope --set x=1 \\\n"
        "#       --arms base\n"
        "name: x  # as in ablations/<row>.yaml and docs/evaluation.md\n"
        "policy: {checkpoint: docs/not_a_comment.md}\n"
    )
    assert yaml_problems(cfg) == [
        "config file missing_gate.yaml: not found",
        "path docs/nowhere.md: does not exist",
        "config experiments/nope: not a bundled config",
        "config experiments/nope (etts run): not found",
    ]


@pytest.mark.parametrize(
    "doc", DOCS,
    ids=[str(d.relative_to(ROOT)) for d in DOCS],
)
def test_every_path_config_and_command_named_in_the_docs_exists(doc):
    assert problems(doc) == []


def test_the_checker_finds_what_a_rename_leaves_behind(tmp_path):
    doc = tmp_path / "page.md"
    doc.write_text(
        "See [x](missing.md), [y](page.md#nowhere) and [z](page.md#a-heading).\n\n# A heading\n\n"
        "`etts run default_tune` and `src/etts/nope.py`, `etts frobnicate`, `experiments/nope`,\n"
        "`python -m etts.nope` and `src/etts/{config,registry}.py` and `etts run $DATA/x.yaml`.\n\n"
        "```bash\netts config --explain strategies/etts && etts run configs/libero.yaml \\\n  --runner ray\n```\n"
    )
    assert problems(doc) == [
        "link missing.md: no such file",
        "link page.md#nowhere: no heading #nowhere in page.md",
        "path configs/libero.yaml: does not exist",
        "config configs/libero.yaml (etts run): not found",
        "config default_tune (etts run): not found",
        "path src/etts/nope.py: does not exist",
        "command etts frobnicate: no such command",
        "config experiments/nope: not a bundled config",
        "module etts.nope: not importable",
    ]


def test_every_experiment_page_is_in_the_index():
    index = (ROOT / "docs/experiments/README.md").read_text()
    pages = sorted(p.name for p in (ROOT / "docs/experiments").glob("*.md") if p.name != "README.md")
    assert [p for p in pages if f"]({p})" not in index] == []


#: product pages: what the product is and how to use it; how it was made lives in docs/experiments/
PRODUCT_PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: a dated timing, an acceptance-criteria heading or development history, each with what it flags
NOTEBOOK = {
    "a date": re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b"),
    "a time of day": re.compile(r"\b[0-2]\d:[0-5]\d(?:[–-][0-2]\d:[0-5]\d)? UTC\b"),
    "the host's load at the time": re.compile(r"\bload ~ ?\d|\bthis (?:loaded )?host\b"),
    "another day's run": re.compile(r"\bon a later day\b|\bin an earlier run\b|\b(?:the )?earlier code\b"),
    "an acceptance-criteria heading": re.compile(r"^#+ (?:Targets\b|.*\btargets?, measured\b)|^\| *targets? *\|", re.M),
    "development history": re.compile(
        r"\b(?:the|a) (?:previous|former|old) default\b|\bgate by gate\b|\bwhen the default's design was chosen\b"
        r"|\buntil the [\w-]+ (?:default|setting) replaced it\b"
        r"|\b(?:this|that|an earlier|a later|the previous|the next|the last) session\b", re.I),
}


def notebook_of(text: str) -> list[str]:
    """What in a product page's text belongs on an experiment page: `what: the matched text`."""
    return [f"{what}: {m.group(0)!r}" for what, rx in NOTEBOOK.items() for m in rx.finditer(text)]


@pytest.mark.parametrize("doc", PRODUCT_PAGES, ids=[str(d.relative_to(ROOT)) for d in PRODUCT_PAGES])
def test_product_pages_carry_no_dated_timing_targets_or_history(doc):
    """A product page says what the product is, how to run it and re-create it, what it measured and
    its limits; dated timings, acceptance lists and how a setting was found go to docs/experiments/."""
    assert notebook_of(doc.read_text()) == []


def test_the_notebook_checker_flags_what_it_should_and_not_product_text():
    assert notebook_of(
        "Final check (2026-12-13 12:07, load ~2), 15:38–18:03 UTC; timed on a later day.\n## Targets\n"
        "## Summary: the targets, measured\n\n| target | measured |\n"
        "How this setting was found, gate by gate. The previous default, LIBERO-Object, stays.\n"
        "It was the embedded default until the LIBERO-Goal setting replaced it; in this session.\n"
    ) == [
        "a date: '2026-12-13'",
        "a time of day: '15:38–18:03 UTC'",
        "the host's load at the time: 'load ~2'",
        "another day's run: 'on a later day'",
        "an acceptance-criteria heading: '## Targets'",
        "an acceptance-criteria heading: '## Summary: the targets, measured'",
        "an acceptance-criteria heading: '| target |'",
        "development history: 'gate by gate'",
        "development history: 'The previous default'",
        "development history: 'until the LIBERO-Goal setting replaced it'",
        "development history: 'this session'",
    ]
    # product text that must pass: a Ray session, a load average as a reported field, a target task
    assert notebook_of(
        "Uses a running Ray session when there is one; each session an equal CPU share.\n"
        "the 1-minute load average (reported); `--target` names the goal; the default's targets list\n"
        "## Tasks, episodes, protocol\n## Action targets\n| arm | success |\nresume this run's store\n"
    ) == []


def test_the_readme_says_what_the_default_runs_as_its_resolved_config_says():
    """The README's `method` block is `etts config default --summary` of the default's headline arm,
    so the description of what runs cannot drift from the config (scripts/readme_results.py fills it)."""
    from etts.explain import summary
    from etts.spec.plan import load_plan

    plan = load_plan("default")
    arm = plan.reference
    block = re.search(r"<!-- method:start -->\n(.*?)\n<!-- method:end -->", (ROOT / "README.md").read_text(), re.S)
    assert block is not None, "README.md has no <!-- method:start --> ... <!-- method:end --> block"
    assert block.group(1) == f"{summary(plan.arms[arm], arm)}\n(`etts config default --summary --arms {arm}`)"


def test_the_readme_is_a_product_page_of_at_most_150_lines():
    """What it is, the two commands, quick start, what the default runs, the results and what they
    show; the rest lives in docs/."""
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 150, len(lines)
