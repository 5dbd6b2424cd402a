"""The README and docs/ stay true to the tree: relative links resolve (anchors included), the README's
Python snippets run, the commands it shows name make targets, modules and scripts that exist, and every
result record is indexed and states its commit."""

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), RESULTS / "README.md"]

_FENCE = re.compile(r"^```.*?^```", re.S | re.M)
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def _prose(text: str) -> str:
  """The page without its fenced code blocks."""
  return _FENCE.sub("", text)


def _slug(heading: str) -> str:
  """GitHub's anchor for a heading: lower case, punctuation dropped (not - or _), spaces to hyphens."""
  return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(page: pathlib.Path) -> set[str]:
  return {_slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", _prose(page.read_text()), re.M)}


def _blocks(page: pathlib.Path, lang: str) -> list[str]:
  return re.findall(rf"^```{lang}\n(.*?)^```", page.read_text(), re.S | re.M)


def test_relative_links_resolve():
  bad = []
  for page in PAGES:
    for target in _LINK.findall(_prose(page.read_text())):
      if re.match(r"[a-z]+:", target):  # http(s), mailto: not checked here
        continue
      path, _, anchor = target.partition("#")
      dest = (page.parent / path).resolve() if path else page
      if not dest.exists():
        bad.append(f"{page.relative_to(ROOT)}: {target} (no such file)")
      elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
        bad.append(f"{page.relative_to(ROOT)}: {target} (no heading #{anchor})")
  assert not bad, "\n".join(bad)


def test_readme_python_snippets_run():
  snippets = _blocks(ROOT / "README.md", "python")
  assert snippets
  for code in snippets:
    exec(compile(code, "README.md snippet", "exec"), {})  # noqa: S102


def test_readme_commands_name_what_exists():
  targets = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), re.M))
  shown = "\n".join(b for page in PAGES for b in _blocks(page, "bash"))
  readme = "\n".join(_blocks(ROOT / "README.md", "bash"))
  assert "make test" in readme and "make eval-mjx" in readme  # CI runs the README's `make test`
  missing = [f"make {t}" for t in re.findall(r"\bmake ([\w-]+)", shown) if t not in targets]
  for mod in re.findall(r"python -m (ucag_jax[\w.]*)", shown):
    base = ROOT / mod.replace(".", "/")
    if not (base.with_suffix(".py").exists() or (base / "__main__.py").exists()):
      missing.append(f"python -m {mod}")
  text = "\n".join(page.read_text() for page in PAGES)
  for script in set(re.findall(r"\bexperiments/[\w/]+\.(?:py|sh)\b", text)):
    if not (ROOT / script).exists():
      missing.append(script)
  assert not missing, missing


def test_every_result_record_is_indexed_and_states_its_commit():
  index = (RESULTS / "README.md").read_text()
  records = sorted(p for p in RESULTS.glob("*.md") if p.name != "README.md")
  assert records
  unindexed = [p.name for p in records if f"]({p.name})" not in index]
  no_commit = [p.name for p in records if not re.search(r"\bCommits?:", "\n".join(p.read_text().split("\n")[:20]))]
  assert not unindexed, f"not in experiments/results/README.md: {unindexed}"
  assert not no_commit, f"no 'Commit:' line in the first 20 lines: {no_commit}"
