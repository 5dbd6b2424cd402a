"""The training progress bar is tqdm's, with no hand-written fallback (issue 17)."""

import builtins
import io
import sys

import pytest

from ucag_jax.train import loop


def test_progress_is_tqdm_and_has_no_printed_fallback(monkeypatch):
  err = io.StringIO()
  monkeypatch.setattr(sys, "stderr", err)
  p = loop._Progress(0, 10, True, "stage")
  p.update(5, 0.5)
  p.close()
  assert type(p.bar).__module__.startswith("tqdm")
  assert "5/10" in err.getvalue()
  quiet = loop._Progress(0, 10, False, "stage")
  quiet.update(5, 0.5)
  quiet.close()
  # Without tqdm (a pinned dependency) there is no silent hand-made bar: the import error surfaces.
  real_import = builtins.__import__

  def no_tqdm(name, *a, **k):
    if name == "tqdm":
      raise ImportError("no tqdm")
    return real_import(name, *a, **k)

  monkeypatch.setattr(builtins, "__import__", no_tqdm)
  monkeypatch.delitem(sys.modules, "tqdm", raising=False)
  with pytest.raises(ImportError):
    loop._Progress(0, 10, True, "stage")
  assert not hasattr(loop._Progress(0, 10, False, "x"), "last_print")
