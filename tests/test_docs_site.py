"""The documentation site's sources, checked without running Sphinx (CI's `make docs` builds it).

The generated configuration page is current and says what conf/ says; every page is reachable
from the home page's toctrees; every relative link in a page, the README and the changelog points
to a file that exists.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
GEN = DOCS / "scripts" / "gen_config.py"


def _gen_config():
    spec = importlib.util.spec_from_file_location("gen_config", GEN)
    module = importlib.util.module_from_spec(spec)
    sys.modules["gen_config"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_configuration_page_is_current():
    result = subprocess.run(
        [sys.executable, str(GEN), "--check"], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_gen_config_check_reports_a_stale_page(tmp_path, monkeypatch, capsys):
    gen = _gen_config()
    stale = tmp_path / "configuration.md"
    stale.write_text(gen.render().replace("| `benchmark.trials` | `100` |", "| `benchmark.trials` | `7` |"))
    monkeypatch.setattr(gen, "PAGE", stale)
    assert gen.main(["--check"]) == 1
    out = capsys.readouterr().out
    assert "-| `benchmark.trials` | `7` |" in out and "+| `benchmark.trials` | `100` |" in out
    assert "python docs/scripts/gen_config.py" in out


def _section(page: str, file: str) -> str:
    """The text of the page's section for one config file, up to the next heading."""
    match = re.search(rf"^#+ conf/{re.escape(file)}\n(.*?)(?=^#)", page + "\n#", re.M | re.S)
    assert match, f"no section for conf/{file}"
    return match.group(1)


def _rows(section: str) -> dict[str, tuple[str, str]]:
    rows = {}
    for line in section.splitlines():
        m = re.match(r"^\| `(?P<key>[^`]+)` \| (?P<value>.*?) \| (?P<comment>.*) \|$", line)
        if m:
            rows[m.group("key")] = (m.group("value"), m.group("comment"))
    return rows


def _dig(tree, dotted: str):
    for part in dotted.split("."):
        tree = tree[part]
    return tree


@pytest.mark.parametrize(
    ("file", "key", "full_key", "comment_words"),
    [
        ("sim/default.yaml", "trials", "benchmark.trials", "scenes per difficulty"),  # @package benchmark
        ("data/default.yaml", "lidar.num_rays", "data.lidar.num_rays", None),  # nested, group package
        ("data/default.yaml", "lidar.max_range", "data.lidar.max_range", "m"),
        ("model/siren.yaml", "net.width", "model.net.width", None),
        ("calibration/default.yaml", "beta", "calibration.beta", "confidence 1 - beta"),
        ("experiment/paper.yaml", "data.states_per_origin", "data.states_per_origin", "pairs per batch"),
        ("train.yaml", "seed", "seed", None),  # a stage config: the root
    ],
)
def test_configuration_page_lists_keys_with_defaults(file, key, full_key, comment_words):
    page = (DOCS / "configuration.md").read_text()
    rows = _rows(_section(page, file))
    assert full_key in rows, f"{full_key} missing from the section of conf/{file}"
    value, comment = rows[full_key]
    expected = _dig(yaml.safe_load((ROOT / "conf" / file).read_text()), key)
    assert yaml.safe_load(value.strip("`")) == expected
    if comment_words:
        assert comment_words in comment


def test_configuration_page_pins_the_benchmark_trials_default():
    # the paper's 100 trials a cell; a generator that drops `# @package benchmark` or the value fails
    rows = _rows(_section((DOCS / "configuration.md").read_text(), "sim/default.yaml"))
    assert rows["benchmark.trials"][0] == "`100`"


def test_configuration_page_shows_packages_and_defaults_lists():
    page = (DOCS / "configuration.md").read_text()
    assert "`# @package benchmark`" in _section(page, "sim/default.yaml")
    assert "`# @package _global_`" in _section(page, "experiment/paper.yaml")
    train = _section(page, "train.yaml")
    assert "Defaults list" in train and "- `model: siren`" in train and "- `_self_`" in train


def test_gen_config_line_reader(tmp_path):
    gen = _gen_config()
    conf = tmp_path / "x.yaml"
    conf.write_text(
        "# @package foo\n"
        "# The header.\n"
        "defaults:\n"
        "  - base      # the base option\n"
        "  - _self_\n"
        "a: 1          # one\n"
        "              # and more\n"
        "# above b\n"
        "b:\n"
        "  c: 'x # not a comment'\n"
        "  d: [1, 2]   # a list\n"
        "e:\n"
        "  - 3\n"
        "  - 4\n"
        "f:\n"
    )
    parsed = gen.parse_file(conf, "g/x.yaml")
    assert parsed.package == "foo" and parsed.header == ["The header."]
    assert parsed.defaults == [("base", "the base option"), ("_self_", "")]
    entries = {e.path: (e.raw, e.comment) for e in parsed.entries}
    assert entries["a"] == ("1", "one and more")
    assert entries["b"] == (None, "above b")
    assert entries["b.c"] == ("'x # not a comment'", "")
    assert entries["b.d"] == ("[1, 2]", "a list")
    assert entries["e"] == ("[3, 4]", "")
    assert entries["f"] == ("null", "")
    assert gen.package_of(parsed) == "foo"


def test_gen_config_refuses_what_it_cannot_read(tmp_path):
    gen = _gen_config()
    conf = tmp_path / "x.yaml"
    conf.write_text("a: |\n  text\n")
    with pytest.raises(gen.ConfigParseError):
        gen.parse_file(conf, "x.yaml")


# ---------------------------------------------------------------------------------------------
# Toctrees and links

_FENCE = re.compile(r"^(```+|~~~+|:::+)(.*)$")


def _blocks(text: str):
    """(kind, lines) of each fenced block, kind being the fence's info string."""
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i].strip())
        if m:
            fence, info = m.group(1), m.group(2).strip()
            body = []
            i += 1
            while i < len(lines) and not lines[i].strip().startswith(fence):
                body.append(lines[i])
                i += 1
            yield info, body
        i += 1


def toctree_entries(page: Path) -> list[Path]:
    """The pages a page's toctrees list (entries resolved against the page's folder)."""
    found = []
    for info, body in _blocks(page.read_text()):
        if not info.startswith("{toctree}"):
            continue
        glob = any(line.strip() == ":glob:" for line in body)
        for line in body:
            entry = line.strip()
            if not entry or entry.startswith(":"):
                continue
            m = re.match(r"^.*<(.+)>$", entry)  # "Title <target>"
            target = m.group(1) if m else entry
            if glob and any(c in target for c in "*?["):
                found += sorted(page.parent.glob(target if target.endswith(".md") else target + ".md"))
                continue
            path = page.parent / (target if target.endswith(".md") else target + ".md")
            found.append(path.resolve())
    return [p.resolve() for p in found]


def _pages() -> list[Path]:
    return sorted(p.resolve() for p in [*DOCS.glob("*.md"), *(DOCS / "decisions").glob("*.md")])


def test_every_page_is_reachable_from_the_home_page():
    index = (DOCS / "index.md").resolve()
    seen, todo, missing = {index}, [index], []
    while todo:
        page = todo.pop()
        for entry in toctree_entries(page):
            if not entry.is_file():
                missing.append(f"{page.relative_to(ROOT)} lists {entry.relative_to(ROOT)}, which is missing")
            elif entry not in seen:
                seen.add(entry)
                todo.append(entry)
    assert not missing, "\n".join(missing)
    orphans = [str(p.relative_to(ROOT)) for p in _pages() if p not in seen]
    assert not orphans, f"pages in no toctree reachable from docs/index.md: {orphans}"


_LINK = re.compile(r"!?\[(?:[^\]\\]|\\.)*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_INLINE_CODE = re.compile(r"(`+).*?\1", re.S)


def relative_links(text: str) -> list[str]:
    """The targets of the Markdown links and images that are neither URLs nor in-page anchors."""
    prose = []
    in_fence = None
    for line in text.splitlines():
        m = _FENCE.match(line.strip())
        if in_fence:
            if line.strip().startswith(in_fence):
                in_fence = None
            continue
        if m and not m.group(2).strip().startswith("{"):  # a code block; MyST directives keep their text
            in_fence = m.group(1)
            continue
        prose.append(line)
    body = re.sub(r"<!--.*?-->", "", "\n".join(prose), flags=re.S)
    # the file argument of a MyST figure, image or include directive
    targets = re.findall(r"^[`:]{3,}\{(?:figure|image|include|literalinclude)\}\s+(\S+)", body, re.M)
    body = _INLINE_CODE.sub("", body)
    for target in _LINK.findall(body):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("#"):
            continue  # https:, mailto:, a {role} target, or an anchor on the same page
        targets.append(target)
    return targets


def _link_sources() -> list[Path]:
    sources = [*_pages(), ROOT / "README.md", ROOT / "CHANGELOG.md"]
    return [p for p in sources if p.is_file()]


@pytest.mark.parametrize("source", _link_sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_point_to_existing_files(source):
    dead = []
    for target in relative_links(source.read_text()):
        path = (source.parent / target.split("#", 1)[0]).resolve()
        if not path.exists():
            dead.append(target)
    assert not dead, f"{source.relative_to(ROOT)}: dead relative links {dead}"


def test_link_extraction():
    text = (
        "[a](a.md) ![fig](figures/x.png) [b](b.md#part) [web](https://example.org) [here](#top)\n"
        "`[not](code.md)`\n"
        "```console\n[not](block.md)\n```\n"
        "<!-- [not](comment.md) -->\n"
        '[t](c.md "title")\n'
        "```{figure} figures/y.png\n:alt: y\n```\n"
    )
    assert relative_links(text) == ["figures/y.png", "a.md", "figures/x.png", "b.md#part", "c.md"]
