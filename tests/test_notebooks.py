"""Execute every notebook under ``notebooks/`` top to bottom, so that none can rot (issue 6).

Needs the ``notebooks`` extra (nbclient, nbformat, ipykernel), which the README's install line installs: without it
the test fails saying so (nothing is skipped). The notebooks are shipped executed (``python notebooks/execute.py``
stores their outputs, figures scaled down) so that a reader of the repository page sees them. Each notebook
runs in a fresh ``python3`` kernel whose working directory is a temporary folder, so nothing lands in the
repository (the notebooks themselves write only under ``tempfile.mkdtemp()``). Together they take ~1 minute on
2 cores (most of it the identification in 03).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
CELL_TIMEOUT = 600  # s


#: Largest stored notebook and stored figure (bytes of the file, of the base64 text).
MAX_NOTEBOOK = 300_000
MAX_FIGURE = 40_000


def _kernel_available() -> None:
    import importlib.util

    for name in ("nbclient", "nbformat", "ipykernel"):
        if importlib.util.find_spec(name) is None:
            pytest.fail(f"{name} is not installed: pip install '.[test,notebooks]' (the README's install line)")
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        pytest.fail("no 'python3' Jupyter kernel (python -m ipykernel install --user)")


def test_notebooks_found():
    assert NOTEBOOKS, f"no notebooks under {NOTEBOOK_DIR}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_shipped_executed_with_small_outputs(path: Path):
    """Notebooks are committed executed, top to bottom, with no error, and small."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    code = [c for c in nb["cells"] if c["cell_type"] == "code" and "".join(c["source"]).strip()]
    counts = [c.get("execution_count") for c in code]
    assert counts == list(range(1, len(code) + 1)), f"{path.name}: not executed in order (python notebooks/execute.py)"
    outputs = [o for c in code for o in c.get("outputs", [])]
    assert outputs and not [o for o in outputs if o.get("output_type") == "error"], path.name
    figures = [o["data"]["image/png"] for o in outputs if "image/png" in o.get("data", {})]
    assert figures, f"{path.name}: no figure stored"
    assert max(len("".join(f)) for f in figures) <= MAX_FIGURE, f"{path.name}: a stored figure is too large"
    assert path.stat().st_size <= MAX_NOTEBOOK, f"{path.name}: {path.stat().st_size} bytes stored"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    _kernel_available()
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError

    monkeypatch.chdir(tmp_path)
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    try:
        client.execute()
    except CellExecutionError as exc:
        pytest.fail(f"{path.name} failed:\n{exc}", pytrace=False)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, f"{path.name}: {errors[0].get('ename')}: {errors[0].get('evalue')}"
