"""sphinx-gallery hooks for ``examples/`` (named by string in ``conf.py``, so that the
configuration stays picklable).

- :func:`reset_argv`: the command-line arguments each example runs with in the gallery
  (``sys.argv[1:]``; the examples parse them with argparse in ``main``).
- :func:`png_scraper`: shieldkit draws its figures on a ``matplotlib.figure.Figure`` with
  the Agg canvas and saves them as PNG files (animations as GIF files), never through
  pyplot, so sphinx-gallery's matplotlib scraper does not see them. The gallery gives
  each example that writes a figure an ``--out`` path in a directory of its own; after
  each code block this scraper moves the PNG and GIF files found there into the gallery's images.
- :class:`ExampleOrder`: the order of the examples on the gallery page.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

from sphinx_gallery.scrapers import figure_rst

#: Where the examples write their figures during a build: one directory per example.
FIGURES = Path(tempfile.gettempdir()) / "shieldkit-gallery-figures"

#: Arguments per example (file name -> sys.argv[1:]); ``{figures}`` is replaced by the
#: example's figure directory. Examples not listed run with their defaults.
ARGUMENTS = {
    "compare_cliff.py": ["--out", "{figures}/compare_cliff.png"],
    # MaskablePPO's default 2048 steps take about 15 s; 256 show the same thing.
    "maskable_learner.py": ["--timesteps", "256", "--n-steps", "64"],
    "render_shielded_episode.py": ["--out-dir", "{figures}"],
    "ca_any_env.py": ["--figure", "{figures}/ca_learning_curve.png"],
    "shield_sb3_agent.py": ["--steps", "2000"],
    # The documented run (5 seeds x 20,000 steps) takes minutes: a short one here.
    "cartpole_dqn.py": ["--seeds", "2", "--steps", "2000", "--jobs", "1", "--quiet",
                        "--out", "{figures}/run"],
}

#: The gallery's order: from the first shield to the formal ones.
ORDER = ("quickstart.py", "compare_cliff.py", "custom_predictor.py",
         "wrap_gymnasium_env.py", "ca_any_env.py", "formal_frozenlake.py",
         "shield_sb3_agent.py", "maskable_learner.py", "cartpole_dqn.py", "minigrid_ca.py",
         "render_shielded_episode.py", "test_my_predictor.py")


def _figures(src_file: str) -> Path:
    return FIGURES / Path(src_file).stem


def reset_argv(gallery_conf: dict[str, Any], script_vars: dict[str, Any]) -> list[str]:
    src_file = script_vars["src_file"]
    figures = _figures(src_file)
    shutil.rmtree(figures, ignore_errors=True)
    figures.mkdir(parents=True)
    args = ARGUMENTS.get(Path(src_file).name, [])
    return [arg.replace("{figures}", str(figures)) for arg in args]


def png_scraper(block: Any, block_vars: dict[str, Any], gallery_conf: dict[str, Any],
                **kwargs: Any) -> str:
    figures = _figures(block_vars["src_file"])
    images = []
    found = sorted(p for p in figures.iterdir() if p.suffix in (".png", ".gif")) \
        if figures.is_dir() else []
    for image in found:
        # The gallery names images .png; a GIF keeps its suffix so that it still animates.
        image_path = str(Path(next(block_vars["image_path_iterator"])).with_suffix(image.suffix))
        shutil.move(image, image_path)
        images.append(image_path)
    return figure_rst(images, gallery_conf["src_dir"])


class ExampleOrder:
    """Sort key of sphinx-gallery's ``within_subsection_order``."""

    def __init__(self, src_dir: str) -> None:
        self.src_dir = src_dir

    def __call__(self, filename: str) -> tuple[int, str]:
        name = Path(filename).name
        return (ORDER.index(name) if name in ORDER else len(ORDER), name)

    def __repr__(self) -> str:
        return f"<{type(self).__name__}>"
