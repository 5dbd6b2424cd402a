"""The package's modules import each other without a cycle (imports inside functions included)."""

import ast
import pathlib

import ucag_jax

_ROOT = pathlib.Path(ucag_jax.__file__).parent


def _module_name(path: pathlib.Path) -> str:
  rel = path.relative_to(_ROOT.parent).with_suffix("")
  parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
  return ".".join(parts)


def _graph() -> dict[str, set[str]]:
  mods = {_module_name(p): p for p in _ROOT.rglob("*.py")}
  graph = {m: set() for m in mods}
  for m, p in mods.items():
    pkg = m if p.name == "__init__.py" else m.rpartition(".")[0]
    for node in ast.walk(ast.parse(p.read_text())):
      names = []
      if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
      elif isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
          base = ".".join(pkg.split(".")[:len(pkg.split(".")) - node.level + 1] + ([base] if base else []))
        names = [base] + [f"{base}.{a.name}" for a in node.names]
      for n in names:
        while n and n not in mods:  # "ucag_jax.sim.tasks.X" (a name in a module) -> its module
          n = n.rpartition(".")[0]
        # A package's __init__ importing its own submodules is how packages are built, not a cycle.
        if n and n != m and not (p.name == "__init__.py" and n.startswith(m + ".")):
          graph[m].add(n)
  return graph


def _cycle(graph):
  state, stack = {}, []

  def visit(m):
    state[m] = 1
    stack.append(m)
    for n in sorted(graph[m]):
      if state.get(n) == 1:
        return stack[stack.index(n):] + [n]
      if n not in state:
        found = visit(n)
        if found:
          return found
    stack.pop()
    state[m] = 2
    return None

  for m in sorted(graph):
    if m not in state:
      found = visit(m)
      if found:
        return found
  return None


def test_no_import_cycle():
  graph = _graph()
  assert len(graph) > 50 and graph["ucag_jax.data.loader"], "the module graph was not read"
  cyc = _cycle(graph)
  assert cyc is None, "import cycle: " + " -> ".join(cyc)
