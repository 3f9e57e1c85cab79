"""The notebooks in notebooks/ are committed executed, plots included (a reader on a code host sees
them); a quick re-execution (TAPJAX_QUICK=1, by notebooks/execute.py) runs without error and
draws the same plots; JupyterLab (``make notebook``) serves them."""

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import nbformat
import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
IDS = [p.name for p in NOTEBOOKS]
MAX_PNG = 150_000  # characters of one embedded PNG as stored (base64)
MAX_NOTEBOOK = 500_000  # bytes of a committed notebook


def code_cells(nb) -> list[tuple[int, nbformat.NotebookNode]]:
  return [(i, c) for i, c in enumerate(nb.cells) if c.cell_type == "code"]


def errors(nb) -> list[str]:
  return [
    f"cell {i}: {o.ename}: {o.evalue}"
    for i, c in code_cells(nb)
    for o in c.outputs
    if o.output_type == "error"
  ]


def pngs(cell) -> list[str]:
  return [o.data["image/png"] for o in cell.outputs if "image/png" in o.get("data", {})]


def image_counts(nb) -> dict[int, int]:
  """{cell index: number of image/png outputs} of the cells that have any."""
  return {i: len(pngs(c)) for i, c in code_cells(nb) if pngs(c)}


def test_there_are_notebooks():
  assert {"maze.ipynb", "potentials.ipynb"} <= set(IDS)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_committed_notebook_is_executed_with_its_plots(path):
  assert path.stat().st_size < MAX_NOTEBOOK, f"{path.name}: {path.stat().st_size} bytes"
  nb = nbformat.read(path, as_version=4)
  cells = code_cells(nb)
  # One kernel, top to bottom, every cell once: execution counts 1, 2, ..., n.
  assert [c.execution_count for _, c in cells] == list(range(1, len(cells) + 1))
  assert not errors(nb)
  shows = {i for i, c in cells if "plt.show()" in c.source}
  assert shows and set(image_counts(nb)) == shows, "a cell that shows a figure has no image"
  for i, c in cells:
    for png in pngs(c):
      assert len(png) < MAX_PNG, f"{path.name} cell {i}: a PNG of {len(png)} characters"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_quick_reexecution_draws_the_committed_plots(path, tmp_path):
  committed = path.read_bytes()
  out = tmp_path / path.name
  # A compilation cache per notebook: no two processes write the same entries.
  cache = ROOT / ".jax_cache" / f"notebook-{path.stem}"
  env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache))
  proc = subprocess.run(
    [sys.executable, str(ROOT / "notebooks" / "execute.py"), "--quick", "--out", str(out), path],
    cwd=tmp_path,
    env=env,
    capture_output=True,
    text=True,
    timeout=600,
  )
  assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
  executed = nbformat.read(out, as_version=4)
  assert not errors(executed)
  assert all(c.execution_count is not None for _, c in code_cells(executed))
  assert image_counts(executed) == image_counts(nbformat.reads(committed.decode(), as_version=4))
  assert path.read_bytes() == committed, "a quick run rewrote the committed notebook"


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def test_jupyterlab_serves_the_notebooks(tmp_path):
  token, port = secrets.token_hex(16), _free_port()
  jupyter = Path(sys.executable).parent / "jupyter"
  # Isolated from the user's Jupyter configuration, runtime files and workspaces.
  env = dict(
    os.environ,
    JUPYTER_CONFIG_DIR=str(tmp_path / "config"),
    JUPYTER_RUNTIME_DIR=str(tmp_path / "runtime"),
    JUPYTERLAB_WORKSPACES_DIR=str(tmp_path / "workspaces"),
  )
  args = [
    str(jupyter),
    "lab",
    "--no-browser",
    f"--port={port}",
    "--ServerApp.port_retries=0",
    "--ServerApp.ip=127.0.0.1",
    f"--ServerApp.token={token}",
    "--allow-root",
    f"--ServerApp.root_dir={ROOT / 'notebooks'}",
  ]
  log = tmp_path / "jupyter.log"
  # No proxy: every request goes to 127.0.0.1.
  opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))

  def get(route: str):
    request = urllib.request.Request(
      f"http://127.0.0.1:{port}{route}", headers={"Authorization": f"token {token}"}
    )
    return opener.open(request, timeout=10)

  with open(log, "wb") as f:
    server = subprocess.Popen(args, stdout=f, stderr=subprocess.STDOUT, env=env, cwd=tmp_path)
  try:
    deadline = time.monotonic() + 60
    while True:
      assert server.poll() is None, f"jupyter lab exited: {log.read_text()[-3000:]}"
      try:
        with get("/api/contents") as response:
          contents = json.load(response)
        break
      except urllib.error.HTTPError:
        raise  # it answers, but refuses
      except (urllib.error.URLError, ConnectionError, TimeoutError):
        assert time.monotonic() < deadline, f"no answer in 60 s: {log.read_text()[-3000:]}"
        time.sleep(0.5)
    listed = {item["name"]: item["type"] for item in contents["content"]}
    assert all(listed.get(name) == "notebook" for name in IDS), listed
    with get("/lab") as response:
      assert response.status == 200
  finally:
    # The test checks serving, not how fast a loaded machine shuts the server down.
    server.send_signal(signal.SIGTERM)
    try:
      server.wait(timeout=10)
    except subprocess.TimeoutExpired:
      server.kill()
      server.wait()
