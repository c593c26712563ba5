"""Sphinx configuration of the documentation site (`make docs`).

The pages are MyST Markdown, so they read the same on GitHub; the API reference comes from the
docstrings (Google style). The build runs with -W -n: a dead internal link, a page outside every
toctree or an unresolved cross-reference fails it. docs/decisions/documentation-generator.md says
why this generator.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# autodoc imports the packages from the checkout (an editable install finds them too)
sys.path.insert(0, str(ROOT))

project = "OCR safety filter"
author = "OCR safety filter authors"
copyright = "the OCR safety filter authors"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx_autodoc_typehints",
]

source_suffix = {".md": "markdown"}
root_doc = "index"
# scripts and result files live beside the pages but are not pages
exclude_patterns = ["_build", "scripts", "results", "Thumbs.db", ".DS_Store"]

# MyST: ::: fences, definition lists, $...$ maths, and an anchor per heading down to level 4,
# so [text](page.md#a-heading) resolves and a dead anchor fails the build
myst_enable_extensions = ["colon_fence", "deflist", "dollarmath", "amsmath"]
myst_heading_anchors = 4

# autodoc: members in source order, type hints from the signatures (sphinx-autodoc-typehints)
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
add_module_names = False  # the section heading names the module
typehints_use_signature = False
typehints_use_signature_return = False
always_document_param_types = False  # a parameter the docstring leaves out stays out
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

# no intersphinx: the build needs no network. Types of the libraries below cannot resolve without
# their inventories, so nitpicky mode ignores them (and only them); every reference into this
# project must resolve.
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|np|numpy\.typing|npt)(\..*)?"),
    (r"py:.*", r"(torch|onnxruntime|ort|onnx|mujoco|lcm|jax|scipy|lightning|omegaconf|hydra)(\..*)?"),
    (r"py:.*", r"(gymnasium|gym|stable_baselines3)(\..*)?"),
    (r"py:.*", r"(collections\.abc|typing|pathlib|os|dataclasses|enum|io|concurrent\.futures)\..*"),
    (r"py:.*", r"(Path|PathLike|Callable|Iterable|Iterator|Mapping|Sequence|Any|Self|TextIO|BinaryIO)"),
    (r"py:.*", r"(ndarray|NDArray|DTypeLike|ArrayLike|float64|float32|int64|bool_|dtype)"),
    # the LCM message classes: lcm-gen writes them into ocr_node/ocr_lcm, which api.md leaves out
    (r"py:class", r"(ocr_node\.ocr_lcm|lcm)\..*"),
    (r"py:class", r"LCM"),
]

# a `# comment` line in a ```console block reads to Pygments as a root prompt, and an apostrophe
# in it as an open quote; the block still renders (uncoloured), so this one warning is not an error
suppress_warnings = ["misc.highlighting_failure"]

html_theme = "furo"
html_title = "OCR safety filter"
html_static_path: list[str] = []


def _skip_namedtuple_fields(app, what, name, obj, skip, options):
    """Leave out a NamedTuple's field accessors: the class's Attributes section documents them."""
    if type(obj).__name__ == "_tuplegetter" or (getattr(obj, "__doc__", None) or "").startswith(
        "Alias for field number"
    ):
        return True
    return None


def setup(app):
    app.connect("autodoc-skip-member", _skip_namedtuple_fields)
