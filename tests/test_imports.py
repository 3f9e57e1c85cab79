"""tapjax's modules import downward only (no import cycle, function-local imports included), and
the config is plain data: it imports no implementation, and the names it offers are the
registries' names."""

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "tapjax"


def _modules() -> dict[str, Path]:
  mods = {}
  for path in PACKAGE.rglob("*.py"):
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
  return mods


def _type_checking_only(tree: ast.Module) -> set[int]:
  """ids of the import nodes under ``if TYPE_CHECKING:`` (annotations only: never run)."""
  skip = set()
  for node in ast.walk(tree):
    if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
      skip |= {id(n) for n in ast.walk(node)}
  return skip


def import_graph() -> dict[str, set[str]]:
  """Module -> the tapjax modules it imports, anywhere in its body. Importing ``tapjax.a.b``
  from outside package ``tapjax.a`` runs ``tapjax/a/__init__.py`` too, so that is an edge."""
  mods = _modules()
  graph = {}
  for name, path in mods.items():
    tree = ast.parse(path.read_text())
    skip = _type_checking_only(tree)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets = set()
    for node in ast.walk(tree):
      if id(node) in skip:
        continue
      if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
      elif isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
          up = package.split(".")[: len(package.split(".")) - node.level + 1]
          base = ".".join(up + ([base] if base else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
      else:
        continue
      for target in names:
        while target and target not in mods:  # `import tapjax.x.y` of an attribute
          target = target.rpartition(".")[0]
        parts = target.split(".")
        for i in range(2, len(parts) + 1):  # the target and the packages it is inside
          t = ".".join(parts[:i])
          if t in mods and t != name and not package.startswith(t):
            targets.add(t)
    graph[name] = targets
  return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
  """The strongly connected components of more than one module (Tarjan)."""
  index, low, stack, on, found = {}, {}, [], set(), []

  def visit(v):
    index[v] = low[v] = len(index)
    stack.append(v)
    on.add(v)
    for w in graph[v]:
      if w not in index:
        visit(w)
        low[v] = min(low[v], low[w])
      elif w in on:
        low[v] = min(low[v], index[w])
    if low[v] == index[v]:
      component = []
      while not component or component[-1] != v:
        component.append(stack.pop())
        on.discard(component[-1])
      if len(component) > 1:
        found.append(sorted(component))

  for v in sorted(graph):
    if v not in index:
      visit(v)
  return found


def test_no_import_cycle():
  graph = import_graph()
  assert "tapjax.trainer" in graph and "tapjax.config" in graph["tapjax.trainer"]
  assert _cycles(graph) == []


def test_the_cycle_check_finds_a_cycle():
  assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_config_imports_no_implementation():
  code = (
    "import sys; import tapjax.config; "
    "print(sorted({m.split('.')[0] for m in sys.modules} & {'jax', 'flax', 'optax', 'mujoco', "
    "'chex', 'numpy', 'brax'}), sorted(m for m in sys.modules if m.startswith('tapjax')))"
  )
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
  heavy, loaded = out.stdout.split("] [")
  assert heavy == "[", heavy
  assert set(eval("[" + loaded)) <= {  # noqa: S307 (our own subprocess's repr of a list)
    "tapjax",
    "tapjax.choices",
    "tapjax.config",
    "tapjax.errors",
    "tapjax.ports",
    "tapjax.rundir",
    "tapjax.tasks",
  }


def test_the_registries_offer_the_configs_names():
  from tapjax import agents, choices, networks, shaping
  from tapjax.shaping import hurl

  assert tuple(agents.AGENTS) == choices.ALGOS
  assert tuple(choices.DEFAULT_POLICY_FREQ) == choices.ALGOS
  assert tuple(shaping.METHODS) == choices.SHAPINGS
  assert hurl.HEURISTICS == choices.HURL_HEURISTICS
  assert networks.MATMUL_DTYPES is choices.MATMUL_DTYPES
