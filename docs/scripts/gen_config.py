"""Write docs/configuration.md, the configuration reference, from the YAML files under conf/.

    python docs/scripts/gen_config.py            # (re)write the page
    python docs/scripts/gen_config.py --check    # exit 1 with a diff when the committed page is stale

Every stage config (conf/*.yaml) and every option of every config group (conf/<group>/*.yaml) gets
a section: its header comment, its Hydra ``# @package`` line and defaults list as such, and one
row per key with the full dotted path that a command-line override uses, the default exactly as
written in the file and the comment on the key's line (with any comment lines directly above it).

The YAML is read line by line, because a YAML loader drops the comments; every file's keys and
values are then checked against PyYAML's reading of the same file, so a layout the line reader
does not understand stops the script instead of producing a wrong page.
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "conf"
PAGE = ROOT / "docs" / "configuration.md"
COMMAND = "python docs/scripts/gen_config.py"

_KEY = re.compile(r"^(?P<key>[A-Za-z_$][\w$.\-]*)\s*:(?:\s+(?P<rest>.*))?$")
_PACKAGE = re.compile(r"^#\s*@package\s+(?P<package>\S+)\s*$")


class ConfigParseError(ValueError):
    """A line of a config file that the line reader does not support, or a disagreement with PyYAML."""


@dataclass
class Entry:
    """One key of a config file: its dotted path inside the file, its raw default and its comment.

    ``raw`` is None for a key that holds a nested mapping (shown only when it has a comment).
    """

    path: str
    raw: str | None
    comment: str
    line: int


@dataclass
class ConfigFile:
    """What the page shows of one YAML file."""

    rel: str  # path relative to conf/, e.g. "sim/default.yaml"
    header: list[str] = field(default_factory=list)
    package: str | None = None  # the `# @package` line's value, when there is one
    defaults: list[tuple[str, str]] = field(default_factory=list)  # (item, comment)
    entries: list[Entry] = field(default_factory=list)


def split_comment(text: str) -> tuple[str, str, int]:
    """Split ``value  # comment`` at the first ``#`` outside quotes that follows whitespace.

    Returns the value, the comment and the index of its ``#`` in ``text`` (-1 without one).
    """
    quote = None
    i = 0
    while i < len(text):
        c = text[i]
        if quote:
            if c == "\\" and quote == '"':
                i += 1
            elif c == quote:
                quote = None
        elif c in "'\"" and (i == 0 or text[i - 1] in " [{,:"):
            quote = c
        elif c == "#" and (i == 0 or text[i - 1] in " \t"):
            return text[:i].rstrip(), text[i + 1 :].strip(), i
        i += 1
    return text.rstrip(), "", -1


def parse_file(path: Path, rel: str) -> ConfigFile:
    """Read one config file line by line (block mappings, flow values, block sequences of scalars)."""
    out = ConfigFile(rel=rel)
    lines = path.read_text().splitlines()
    stack: list[tuple[int, str]] = []  # (indent, key) of the open mappings
    pending: list[str] = []  # comment lines waiting for the key below them
    seq: tuple[int, str, list[str], Entry | None] | None = None  # an open block sequence
    seen_key = False
    last: Entry | None = None  # the entry whose line comment a continuation line extends
    last_comment_col = -1

    def where(n: int) -> str:
        return f"conf/{rel}:{n}"

    def close_sequence() -> None:
        nonlocal seq
        if seq is None:
            return
        _indent, key_path, items, entry = seq
        if key_path == "defaults":
            pass  # already in out.defaults
        else:
            assert entry is not None
            entry.raw = "[" + ", ".join(items) + "]"
        seq = None

    for n, line in enumerate(lines, start=1):
        if "\t" in line[: len(line) - len(line.lstrip())]:
            raise ConfigParseError(f"{where(n)}: a tab in the indentation")
        stripped = line.strip()
        indent = len(line) - len(line.lstrip(" "))
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = _PACKAGE.match(stripped)
            if m and not seen_key:
                out.package = m.group("package")
                continue
            text = stripped[1:].strip()
            if last is not None and indent == last_comment_col:
                last.comment = f"{last.comment} {text}".strip()
                continue
            if not seen_key:
                out.header.append(text)
            else:
                pending.append(text)
            continue
        seen_key = True
        last = None
        if stripped.startswith("- ") or stripped == "-":
            if seq is None or indent < seq[0]:
                raise ConfigParseError(f"{where(n)}: a sequence item outside a block sequence")
            item, comment, _ = split_comment(stripped[1:].strip())
            if seq[1] == "defaults":
                out.defaults.append((item, comment))
            else:
                if comment:
                    raise ConfigParseError(f"{where(n)}: a comment on an item of a value's block sequence")
                m = _KEY.match(item)
                seq[2].append("{" + item + "}" if m else item)
            continue
        if seq is not None:
            close_sequence()
        m = _KEY.match(stripped)
        if not m:
            raise ConfigParseError(f"{where(n)}: not a `key: value` line: {stripped!r}")
        while stack and stack[-1][0] >= indent:
            stack.pop()
        key = m.group("key")
        value, comment, hash_at = split_comment(m.group("rest") or "")
        # a comment line that starts in the same column continues this line's comment
        last_comment_col = line.rindex(m.group("rest")) + hash_at if hash_at >= 0 else -1
        if value.startswith(("|", ">")):
            raise ConfigParseError(f"{where(n)}: block scalars are not supported")
        dotted = ".".join([k for _, k in stack] + [key])
        # the line's own comment first, then the comment lines above the key
        comment = "; ".join(c for c in (comment, " ".join(pending)) if c)
        pending = []
        if value:
            entry = Entry(dotted, value, comment, n)
            out.entries.append(entry)
        else:
            # a nested mapping or a block sequence: the next line that is not a comment decides
            nxt = next((s for s in lines[n:] if s.strip() and not s.strip().startswith("#")), "")
            nxt_indent = len(nxt) - len(nxt.lstrip(" "))
            if nxt.strip().startswith("-") and nxt_indent >= indent:
                entry = Entry(dotted, "[]", comment, n)
                if dotted != "defaults":
                    out.entries.append(entry)
                seq = (indent, dotted, [], entry)
            elif nxt_indent > indent:
                entry = Entry(dotted, None, comment, n)
                out.entries.append(entry)
                stack.append((indent, key))
            else:
                entry = Entry(dotted, "null", comment, n)
                out.entries.append(entry)
        last = entry
    close_sequence()
    if pending:
        raise ConfigParseError(f"conf/{rel}: comment lines after the last key: {pending!r}")
    check_against_yaml(path, rel, out)
    return out


def _flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(tree, dict) and tree:
        flat: dict[str, Any] = {}
        for key, value in tree.items():
            flat.update(_flatten(value, f"{prefix}.{key}" if prefix else str(key)))
        return flat
    return {prefix: tree}


def check_against_yaml(path: Path, rel: str, parsed: ConfigFile) -> None:
    """Refuse a file whose line reading differs from PyYAML's in a key or a value."""
    expected = _flatten(yaml.safe_load(path.read_text()) or {})
    got: dict[str, Any] = {}
    containers = {e.path for e in parsed.entries if e.raw is None}
    for e in parsed.entries:
        if e.raw is not None:
            got[e.path] = yaml.safe_load(e.raw)
    if parsed.defaults or "defaults" in expected:
        got["defaults"] = [yaml.safe_load(item) for item, _ in parsed.defaults]
    expected = {k: v for k, v in expected.items() if k not in containers}
    if got != expected:
        missing = sorted(set(expected) - set(got))
        extra = sorted(set(got) - set(expected))
        differ = sorted(k for k in set(got) & set(expected) if got[k] != expected[k])
        raise ConfigParseError(
            f"conf/{rel}: the line reader and PyYAML disagree: missing {missing}, extra {extra}, "
            f"different values {[(k, got[k], expected[k]) for k in differ]}"
        )


def package_of(parsed: ConfigFile) -> str:
    """The prefix Hydra gives a file's keys: its `# @package`, else its group's path (root for a stage)."""
    group = str(Path(parsed.rel).parent).replace("\\", "/")
    if parsed.package is not None:
        pkg = parsed.package
        if pkg == "_global_":
            return ""
        if pkg.startswith("_global_."):
            return pkg[len("_global_.") :]
        return pkg.replace("_group_", group.replace("/", "."))
    return "" if group == "." else group.replace("/", ".")


# ---------------------------------------------------------------------------------------------
# Markdown


def code(text: str) -> str:
    """Inline code that survives a table cell: a pipe escaped, backticks fenced by longer ones."""
    text = text.replace("|", "\\|")
    ticks = "``" if "`" in text else "`"
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{ticks}{pad}{text}{pad}{ticks}"


_SPECIAL = re.compile(r"([\\*_<>\[\]$|~])")


def prose(text: str) -> str:
    """A YAML comment as Markdown text: its `code spans` kept, every other markup character escaped."""
    parts = re.split(r"(`[^`]+`)", text)
    return "".join(
        code(p[1:-1]) if p.startswith("`") and p.endswith("`") else _SPECIAL.sub(r"\\\1", p) for p in parts
    )


def render_file(parsed: ConfigFile, level: int) -> list[str]:
    out = [f"{'#' * level} conf/{parsed.rel}", ""]
    group = str(Path(parsed.rel).parent)
    if group not in (".", "hydra"):  # hydra/ is Hydra's own group, placed by every stage config
        out += [f"Selected with `{group}={Path(parsed.rel).stem}`.", ""]
    if parsed.header:
        out += [prose(" ".join(parsed.header)), ""]
    prefix = package_of(parsed)
    if parsed.package is not None:
        where = "the root of the composed config" if prefix == "" else f"`{prefix}.*`"
        out += [f"`# @package {parsed.package}`: its keys are placed at {where}.", ""]
    if parsed.defaults:
        out += ["Defaults list (Hydra composes these in order):", ""]
        for item, comment in parsed.defaults:
            out.append(f"- {code(item)}" + (f": {prose(comment)}" if comment else ""))
        out.append("")
    rows = [e for e in parsed.entries if e.raw is not None or e.comment]
    if rows:
        # a `_global_` file (an experiment) overrides values; every other file sets defaults
        value = "Value" if parsed.package is not None and prefix == "" else "Default"
        out += [f"| Key | {value} | Comment |", "| --- | --- | --- |"]
        for e in rows:
            full = f"{prefix}.{e.path}" if prefix else e.path
            default = code(e.raw) if e.raw is not None else "(the keys below)"
            out.append(f"| {code(full)} | {default} | {prose(e.comment)} |")
        out.append("")
    return out


def render() -> str:
    stages = sorted(CONF.glob("*.yaml"))
    groups = sorted(p for p in CONF.iterdir() if p.is_dir())
    out = [
        "# Configuration reference",
        "",
        f"<!-- generated from conf/ by {COMMAND}: do not edit by hand -->",
        "",
        "Every stage is a [Hydra](https://hydra.cc) app. Its stage config (`conf/<stage>.yaml`)",
        "names a defaults list of config groups (the folders of `conf/`), and each group has one",
        "or more option files. A key is overridden on the command line by its full path as the",
        "**Key** column gives it (`python -m sim.benchmark benchmark.trials=40`), and an option",
        "is selected by its group's name (`python -m sim.benchmark sim=legged`). **Default** is",
        "the value as the file writes it; `${...}` is an OmegaConf interpolation, resolved when",
        "the stage runs. This page is generated from `conf/` by",
        f"`{COMMAND}`; `{COMMAND} --check` tells whether it is current.",
        "",
        "## Stage configs",
        "",
    ]
    for path in stages:
        out += render_file(parse_file(path, path.name), 3)
    out += ["## Config groups", ""]
    for gdir in groups:
        options = sorted(gdir.rglob("*.yaml"))
        names = ", ".join(f"`{p.relative_to(gdir).with_suffix('')}`" for p in options)
        out += [f"### {gdir.name}", "", f"Options: {names}.", ""]
        for path in options:
            out += render_file(parse_file(path, str(path.relative_to(CONF))), 4)
    while out and out[-1] == "":
        out.pop()
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/configuration.md is stale")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = PAGE.read_text() if PAGE.exists() else ""
        if current == text:
            return 0
        diff = difflib.unified_diff(
            current.splitlines(keepends=True),
            text.splitlines(keepends=True),
            fromfile="docs/configuration.md (committed)",
            tofile="docs/configuration.md (from conf/)",
        )
        sys.stdout.writelines(diff)
        print(f"\ndocs/configuration.md is stale: run `{COMMAND}` and commit the page.")
        return 1
    PAGE.write_text(text)
    print(f"wrote {PAGE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
