"""Sphinx configuration of shieldkit's documentation.

The site: the user guide (getting started, which includes the README's commands and ten
lines; the guarantees; formal shields; learners and environments; reproductions and
measurements; development), the examples gallery (run at build time), the API reference
generated from the numpydoc docstrings, the measured reports and figures, the
deprecation policy and the changelog. Build it offline, warnings as errors, every
cross-reference resolved::

    python -m sphinx -W --keep-going -n -b html docs docs/_build/html
    python .ci/check_html.py docs/_build/html  # every docstring rendered

(``pip install -e ".[docs]"``). Nothing is fetched: references to other projects'
objects are not linked (no intersphinx) and are exempted from nitpicky mode by name
below; a broken reference to one of shieldkit's own objects fails the build.
"""

from __future__ import annotations

import builtins
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

import shieldkit_api  # noqa: E402

import shieldkit  # noqa: E402

project = "shieldkit"
author = "the shieldkit authors"
copyright = "shieldkit authors"
release = shieldkit.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "shieldkit_api",  # docs/_ext: each object's home page, references to re-exports
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_ext", "_templates", "auto_examples/*.ipynb",
                    "auto_examples/*.py", "auto_examples/*.zip"]
templates_path = ["_templates"]

html_theme = "furo"
html_title = f"shieldkit {release}"

# ---------------------------------------------------------------------------------- API
# The module pages list what each public module defines and re-exports
# (docs/_ext/shieldkit_api.py); the page list is docs/api/index.rst.
_listed = re.findall(r"^   (shieldkit[\w.]*)$", (DOCS / "api" / "index.rst").read_text(),
                     flags=re.M)
if _listed != list(shieldkit_api.PUBLIC_MODULES):
    raise RuntimeError("docs/api/index.rst and shieldkit_api.PUBLIC_MODULES disagree")

autosummary_generate = True
autosummary_context = {"shieldkit_api": shieldkit_api.API,
                       "shieldkit_members": shieldkit_api.MEMBERS}
autodoc_default_options: dict[str, object] = {}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
# Names imported only under ``if TYPE_CHECKING:`` (``Figure``, ...) are bound for the
# build, so that autodoc can evaluate and link the annotations that use them.
shieldkit_api.bind_type_checking_names()
python_maximum_signature_line_length = 88
add_module_names = False
toc_object_entries_show_parents = "hide"

numpydoc_show_class_members = False  # the class template lists the members (autodoc)
numpydoc_xref_param_type = False
numpydoc_attributes_as_param_list = True
# Unknown or misordered sections (numpydoc would drop an unknown one silently).
numpydoc_validation_checks = {"GL06", "GL07"}

# ------------------------------------------------------------------ nitpicky exceptions
# Other projects' objects (no intersphinx: the build is offline) and Python's own names.
# Only these are exempt: a reference to a shieldkit object must resolve.
_EXTERNAL = ("numpy", "np", "npt", "gymnasium", "gym", "torch", "sklearn", "scipy",
             "matplotlib", "pymunk", "stormpy", "numba", "hypothesis", "pytest", "joblib",
             "typing", "typing_extensions", "collections", "abc", "os", "pathlib",
             "dataclasses", "enum", "types", "concurrent", "zipfile", "json", "io",
             "builtins", "stable_baselines3", "sb3_contrib", "minigrid")
_BUILTINS = sorted(name for name in dir(builtins) if not name.startswith("_"))
# A TypeVar in a signature (persistence.rebuild(config, base: type[T]) -> T) is no target.
nitpick_ignore = [("py:class", "shieldkit.persistence.T")]
nitpick_ignore_regex = [
    (r"py:.*", rf"({'|'.join(map(re.escape, _EXTERNAL))})(\..+)?"),
    (r"py:.*", rf"({'|'.join(map(re.escape, _BUILTINS))})"),
]

# ------------------------------------------------------------------------------- MyST
myst_heading_anchors = 3  # links to sections: "overview.md#the-extras" and the like

# ---------------------------------------------------------------------------- gallery
# examples/ run at build time (docs/_ext/gallery_hooks.py: arguments, figures, order);
# test_my_predictor.py is a pytest file: shown, not run.
sphinx_gallery_conf = {
    "examples_dirs": "../examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/(?!test_)[^/]+\.py$",
    "ignore_pattern": r"__init__\.py",
    "within_subsection_order": "gallery_hooks.ExampleOrder",
    "reset_argv": "gallery_hooks.reset_argv",
    "image_scrapers": ("matplotlib", "gallery_hooks.png_scraper"),
    "abort_on_example_error": True,
    "download_all_examples": False,
    "show_memory": False,
    "capture_repr": (),
    # each example names its card's picture (``# sphinx_gallery_thumbnail_path = ...``, a
    # figure in docs/ of what it does, when it draws none itself); not shown in the code
    "remove_config_comments": True,
    # no computation-time pages: they load DataTables and jQuery from CDNs (the site is
    # offline), and their timings are of the build machine, not of the examples
    "write_computation_times": False,
}
