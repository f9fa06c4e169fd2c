"""The README a newcomer reads first: its first screen, its links, and the extras it explains."""

from __future__ import annotations

import pathlib
import re
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
FIRST_SCREEN = 45  # lines a terminal shows without scrolling, give or take
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: pathlib.Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    return {slug(m.group(1)) for m in re.finditer(r"^#{1,6} (.+)$", text, re.M)}


def test_slug_follows_github():
    assert slug("7. Many machines (`deploy/`)") == "7-many-machines-deploy"
    assert slug("Fig. 7 / 8 (§4, synthetic comparisons)") == "fig-7--8-4-synthetic-comparisons"
    assert slug("5.4 On the realistic world") == "54-on-the-realistic-world"


def test_first_screen_has_the_commands_the_stages_and_where_to_go():
    head = README.read_text(encoding="utf-8").splitlines()[:FIRST_SCREEN]
    text = "\n".join(head)
    assert "pip install '.[plot]' && rfcompass demo" in text
    assert "pip install '.[test]' && ruff check . && pytest -q" in text
    for stage in ("catalog", "world", "tag_sensing", "odometry", "proximity", "localization", "grasp", "planner"):
        assert f"| `{stage}` |" in text, f"the first screen's table has no row for {stage}"
    for reader in ("Run it", "Deploy on three hosts", "Replace a stage", "Record and view", "ROS 2"):
        assert f"**{reader}**" in text, f"the first screen does not say where to go to {reader!r}"


def test_every_relative_link_resolves():
    """Every link of the README and of docs/ to a file of the repository (and its heading) exists."""
    pages = [README, *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    checked = 0
    for page in pages:
        text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
        for target in LINK.findall(text):
            if re.match(r"[a-z]+:", target):
                continue  # another site's
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            checked += 1
            if not dest.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                broken.append(f"{page.relative_to(ROOT)}: {target} (no such heading)")
    assert checked > 30, "found almost no links: the pattern is not reading the pages"
    assert not broken, "\n".join(broken)


def test_every_extra_is_tested_and_explained():
    """`[test]` installs what every optional extra brings, and the README says why each extra was chosen."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]

    def name(req: str) -> str:
        return re.split(r"[<>=!~\[; ]", req, maxsplit=1)[0].lower()

    tested = {name(r) for r in extras["test"]}
    for extra, reqs in extras.items():
        assert {name(r) for r in reqs} <= tested, f"[test] leaves out {extra}'s {({name(r) for r in reqs} - tested)}"
    table = README.read_text(encoding="utf-8").split("### Optional extras", 1)[1].split("\n\n")[1]
    rows = {line.split("|")[1].strip().strip("`"): line for line in table.splitlines()[2:]}
    others = {name(r) for extra, reqs in extras.items() if extra != "test" for r in reqs}
    for extra, reqs in extras.items():
        assert extra in rows, f"the README's extras table does not explain [{extra}]"
        # [test]'s row names what it adds to the other extras ("every package of the extras above")
        for n in {name(r) for r in reqs} - (others if extra == "test" else set()):
            assert f"`{n}`" in rows[extra], f"the README's row of [{extra}] does not name {n}"
