"""The shipped documents agree with the code: citations resolve, links exist, the
tables of docs/method.md are those the code prints, its DH parameters are the model's.
"""

import importlib.util
import math
import re
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import jaxcollab as jc

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
METHOD = DOCS / "method.md"
SECTIONS = 11  # §1-§11, numbered as the docstrings cite them

CITATION = re.compile(r"docs/method\.md\s+§(\d+)(?:\s*[-–]\s*§?(\d+))?")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$", re.M)
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def _gen_tables():
    spec = importlib.util.spec_from_file_location("gen_tables", DOCS / "gen_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def cited_sections(text):
    """Every section number a text cites as ``docs/method.md §N`` or ``§N-§M``."""
    out = set()
    for m in CITATION.finditer(text):
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) else lo
        out.update(range(lo, hi + 1))
    return out


def section_numbers(markdown):
    """Numbers of the ``## §N ...`` headings, in order."""
    return [int(m.group(1)) for m in re.finditer(r"^## §(\d+)\s", markdown, re.M)]


def slug(heading):
    """GitHub's anchor for a heading: lowercase, punctuation dropped, spaces to '-'."""
    text = re.sub(r"`", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def broken_links(path: Path):
    """Relative links of a Markdown file whose target file, or anchor, does not exist."""
    text = path.read_text()
    text = re.sub(r"```.*?```", "", text, flags=re.S)  # code blocks hold no links
    bad = []
    for m in LINK.finditer(text):
        target = m.group(1)
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I):  # http:, mailto:, ...
            continue
        file, _, anchor = target.partition("#")
        dest = path if not file else (path.parent / file)
        if not dest.exists():
            bad.append(target)
        elif anchor and dest.suffix == ".md":
            anchors = {slug(h) for _, h in HEADING.findall(dest.read_text())}
            if anchor not in anchors:
                bad.append(target)
    return bad


def _sources():
    files = sorted((ROOT / "jaxcollab").rglob("*.py")) + sorted((ROOT / "tests").glob("*.py"))
    files += sorted(DOCS.glob("*.md")) + [ROOT / "README.md", ROOT / "models" / "README.md"]
    return [f for f in files if f.exists() and f != Path(__file__).resolve()]


def _markdown_files():
    return sorted(DOCS.glob("*.md")) + [ROOT / "README.md"]


# -- the helpers themselves can fail ------------------------------------------------------


def test_helpers_detect_what_they_should(tmp_path):
    assert cited_sections("see docs/method.md §7 and (docs/method.md §6-§8)") == {6, 7, 8}
    assert cited_sections("docs/method.md\n    §3 extension") == {3}
    assert section_numbers("## §1 A\ntext\n## §12 B\n### §3 not a section\n") == [1, 12]
    assert slug("§6 The constraints (11)-(17)") == "6-the-constraints-11-17"
    assert slug("Where a ramp starts: real or last") == "where-a-ramp-starts-real-or-last"
    (tmp_path / "a.md").write_text("# Title\n## Sub part\n")
    doc = tmp_path / "doc.md"
    doc.write_text(
        "[ok](a.md) [ok](a.md#sub-part) [gone](b.md) [bad anchor](a.md#nope) "
        "![img](missing.png) [web](https://example.org/x.md) [self](#here)\n"
        "```\n[not a link](nowhere.md)\n```\n## Here\n"
    )
    assert broken_links(doc) == ["b.md", "a.md#nope", "missing.png"]


# -- docs/method.md ----------------------------------------------------------------------


def test_sections_are_numbered_as_cited():
    assert section_numbers(METHOD.read_text()) == list(range(1, SECTIONS + 1))


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_method_citations_resolve(path):
    present = set(section_numbers(METHOD.read_text()))
    missing = sorted(cited_sections(path.read_text()) - present)
    assert not missing, f"{path.relative_to(ROOT)} cites docs/method.md §{missing}, not there"


def test_the_code_cites_method_md():
    """The citation scan sees the docstrings (else the test above passes vacuously)."""
    cited = set()
    for path in sorted((ROOT / "jaxcollab").rglob("*.py")):
        cited |= cited_sections(path.read_text())
    assert {2, 3, 6, 7, 10} <= cited


@pytest.mark.parametrize("name", ["params", "robot"])
def test_generated_tables_are_current(name):
    gen = _gen_tables()
    shown = gen.between(METHOD.read_text(), name)
    assert shown is not None, f"docs/method.md has no {gen.markers(name)} markers"
    assert shown == gen.TABLES[name]().strip(), (
        f"the {name} table of docs/method.md differs from the code: "
        "run `python docs/gen_tables.py --write`"
    )


def test_params_table_shows_each_preset_value():
    """Independent of the generator's formatting: each experiment's own values appear
    in its column (the generator could print the wrong preset)."""
    gen = _gen_tables()
    table = gen.between(METHOD.read_text(), "params").splitlines()
    header = [c.strip() for c in table[0].strip("|").split("|")]
    for name in jc.presets.NAMES:
        col = next(i for i, c in enumerate(header) if c.startswith(f"`{name}`"))
        for leaf, v in jc.ControllerParams.paper(name).flat().items():
            row = next(r for r in table if r.startswith(f"| `{leaf}` |"))
            cell = [c.strip() for c in row.strip("|").split("|")][col].strip("()")
            got = np.array([float(x) for x in cell.split(",")])
            np.testing.assert_allclose(got, np.ravel(np.asarray(v)), rtol=1e-6)


def _dh_from_method():
    text = METHOD.read_text().split("## §11", 1)[1]

    def values(name):
        m = re.search(rf"^{name}\s*=\s*\(([^)]*)\)", text, re.M)
        assert m, f"docs/method.md §11 gives no {name} = (...)"
        out = []
        for item in m.group(1).split(","):
            item = item.strip()
            sign = -1.0 if item.startswith("-") else 1.0
            item = item.lstrip("+-")
            if item.startswith("pi"):
                den = item.partition("/")[2]
                out.append(sign * math.pi / (float(den) if den else 1.0))
            else:
                out.append(sign * float(item))
        return np.array(out)

    m = re.search(r"^frame_0 in B: origin \(([^)]*)\) m, rotated Ry\(pi/2\)", text, re.M)
    assert m, "docs/method.md §11 gives no 'frame_0 in B: origin (...) m, rotated Ry(pi/2)'"
    mount = np.eye(4)
    mount[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # Ry(pi/2)
    mount[:3, 3] = [float(x) for x in m.group(1).split(",")]
    return values("d"), values("alpha"), mount


def _dh_pose(d, alpha, q):
    T = np.eye(4)
    for qi, di, ai in zip(q, d, alpha):
        c, s, ca, sa = np.cos(qi), np.sin(qi), np.cos(ai), np.sin(ai)
        Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        Tz = np.eye(4)
        Tz[2, 3] = di
        Rx = np.array([[1, 0, 0, 0], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1]])
        T = T @ Rz @ Tz @ Rx
    return T


def test_dh_parameters_are_the_models():
    """The mount and DH chain of §11 give the model's TCP pose in B for random q."""
    d, alpha, mount = _dh_from_method()
    robot = jc.load_robot(jc.models.path("mobile_lwr4"))
    assert d.shape == alpha.shape == (robot.nj,)
    tol = 1e-9 if jnp.result_type(float) == jnp.float64 else 1e-5
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(np.asarray(robot.q_lo), np.asarray(robot.q_hi))
        p, R = (np.asarray(x, float) for x in jc.tcp_pose(robot, jnp.asarray(q)))
        T_bt = np.eye(4)
        T_bt[:3, :3], T_bt[:3, 3] = R, p
        np.testing.assert_allclose(mount @ _dh_pose(d, alpha, q), T_bt, atol=tol)


# -- every document -----------------------------------------------------------------------


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(path):
    assert not broken_links(path), f"{path.relative_to(ROOT)}: broken links {broken_links(path)}"


@pytest.mark.parametrize(
    "path",
    sorted(DOCS.glob("*")) + sorted((ROOT / "jaxcollab").rglob("*.py")) + [ROOT / "README.md"],
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_nothing_cites_outside_the_repository(path):
    text = path.read_text()
    assert "shared/" not in text, (
        f"{path.relative_to(ROOT)} refers to a file outside the repository"
    )
    assert "SPEC §" not in text, f"{path.relative_to(ROOT)} cites SPEC; cite docs/method.md §N"
