"""Execute the notebooks in place, storing their outputs (so that a reader of the repository page sees them).

Usage::

    python notebooks/execute.py [NOTEBOOK.ipynb ...]      # default: every notebook here

Each runs top to bottom in a fresh ``python3`` kernel whose working directory is a temporary folder (nothing
lands in the repository but the notebook); the execution counts are renumbered from 1 and the kernel's
run-dependent metadata (timings) dropped, so that an unchanged notebook gives a small diff; figures are stored
scaled down (:func:`shrink_png`).
``tests/test_notebooks.py`` runs them again and checks the stored outputs stay small.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
CELL_TIMEOUT = 600  # s
#: Stored figures are scaled down to this width (px) and area (px²) on an adaptive palette: a repository page
#: shows them, a reader who wants them sharp runs the notebook.
MAX_WIDTH = 640
MAX_AREA = 640 * 400
PALETTE = 32


def shrink_png(data: str) -> str:
    """A base64 PNG scaled to at most :data:`MAX_WIDTH` px wide and :data:`MAX_AREA` px², on a
    :data:`PALETTE`-colour palette."""
    import base64
    import io

    from PIL import Image

    img = Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB")
    f = min(1.0, MAX_WIDTH / img.width, (MAX_AREA / (img.width * img.height)) ** 0.5)
    if f < 1.0:
        img = img.resize((round(img.width * f), round(img.height * f)), Image.LANCZOS)
    buf = io.BytesIO()
    # an octree palette keeps the lines' distinct colours (median cut merged the blues and greens)
    img = img.quantize(colors=PALETTE, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    img.save(buf, format="PNG", optimize=True)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def execute(path: Path) -> None:
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    with tempfile.TemporaryDirectory() as tmp:
        NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3", resources={"metadata": {"path": tmp}}).execute()
    for cell in nb.cells:
        cell.get("metadata", {}).pop("execution", None)
        for out in cell.get("outputs", []):
            if "image/png" in out.get("data", {}):
                out["data"]["image/png"] = shrink_png(out["data"]["image/png"])
    nb.metadata.pop("widgets", None)
    nbformat.write(nb, path)


def main(argv: list[str]) -> int:
    paths = [Path(a) for a in argv] or sorted(HERE.glob("*.ipynb"))
    for p in paths:
        execute(p)
        print(f"executed {p} ({p.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
