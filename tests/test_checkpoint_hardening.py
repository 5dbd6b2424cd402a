"""Checkpoints refuse damaged files cleanly (CheckpointError naming the file) and clean killed saves (issue 17)."""

import io
import os
import struct
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from ucag_jax.train import checkpoint as ckpt


def _params():
  rng = np.random.default_rng(0)
  return {"w": rng.normal(size=(4, 3)).astype(np.float32), "b": np.zeros(3, np.float32)}


def _save(tmp_path, step=1):
  return ckpt.save(str(tmp_path), _params(), step=step, keep=None)


def _patch_central(path, member_suffix, offset, fmt, value):
  """Overwrite one field of a member's central-directory record (offset from its PK\\x01\\x02 signature)."""
  data = bytearray(open(path, "rb").read())
  pos = 0
  while True:
    pos = data.index(b"PK\x01\x02", pos)
    n = struct.unpack_from("<H", data, pos + 28)[0]
    name = bytes(data[pos + 46:pos + 46 + n]).decode()
    if name.endswith(member_suffix):
      struct.pack_into(fmt, data, pos + offset, value)
      break
    pos += 4
  open(path, "wb").write(bytes(data))


@pytest.mark.parametrize("member", ["params/w.npy", "__meta__.npy"])
@pytest.mark.parametrize("field,offset,value", [("compression method", 10, 99), ("version needed", 6, 0xFF)])
def test_damaged_central_directory_is_a_checkpoint_error(tmp_path, member, field, offset, value):
  path = _save(tmp_path)
  _patch_central(path, member, offset, "<H", value)
  with pytest.raises(ckpt.CheckpointError, match="step_00000001.npz"):
    ckpt.restore(path)


def test_huge_npy_header_is_refused_before_allocating(tmp_path):
  """A member whose .npy header claims 10^12 float32 (3.6 TiB) in a few bytes: refused from the sizes."""
  path = _save(tmp_path)
  with zipfile.ZipFile(path) as z:
    members = {n: z.read(n) for n in z.namelist()}
  buf = io.BytesIO()
  np.lib.format.write_array_header_1_0(buf, {"descr": "<f4", "fortran_order": False, "shape": (10**12,)})
  members["params/w.npy"] = buf.getvalue() + b"\0" * 48  # what the real leaf held
  with zipfile.ZipFile(path, "w") as z:  # a consistent zip (right CRCs), lying only in the .npy header
    for n, d in members.items():
      z.writestr(n, d)
  with pytest.raises(ckpt.CheckpointError, match=r"step_00000001\.npz.*params/w\.npy.*claims shape \(1000000000000,\)"):
    ckpt.restore(path)


def test_zip_directory_claiming_more_bytes_than_the_file_is_refused(tmp_path):
  path = _save(tmp_path)
  _patch_central(path, "params/w.npy", 24, "<I", 4_000_000_000)  # uncompressed size
  _patch_central(path, "params/w.npy", 20, "<I", 4_000_000_000)  # compressed size
  with pytest.raises(ckpt.CheckpointError, match="step_00000001.npz"):
    ckpt.restore(path)


def test_object_dtype_member_is_refused(tmp_path):
  path = _save(tmp_path)
  with zipfile.ZipFile(path) as z:
    members = {n: z.read(n) for n in z.namelist()}
  buf = io.BytesIO()
  np.lib.format.write_array(buf, np.array([None, 1], dtype=object), allow_pickle=True)
  members["params/b.npy"] = buf.getvalue()
  with zipfile.ZipFile(path, "w") as z:
    for n, d in members.items():
      z.writestr(n, d)
  with pytest.raises(ckpt.CheckpointError, match="pickle"):
    ckpt.restore(path)


def test_the_train_cli_handler_reports_a_damaged_directory(tmp_path):
  """The damaged-directory error is one the CLI catches (CheckpointError), not NotImplementedError."""
  path = _save(tmp_path)
  _patch_central(path, "params/w.npy", 10, "<H", 99)
  try:
    ckpt.restore(str(tmp_path))
  except ckpt.CheckpointError as e:
    assert path in str(e)
  else:
    raise AssertionError("no error")


def _dead_pid():
  p = subprocess.Popen([sys.executable, "-c", "pass"])
  p.wait()
  return p.pid


def test_a_killed_saves_temporary_is_cleaned_by_the_next_save(tmp_path):
  d = str(tmp_path)
  stale = os.path.join(d, f".step_00000009.npz.tmp.{_dead_pid()}")
  open(stale, "wb").write(b"partial")  # SIGKILL mid-save leaves this
  live = os.path.join(d, f".step_00000010.npz.tmp.{os.getppid()}")  # a live writer's: left alone
  open(live, "wb").write(b"writing")
  other = os.path.join(d, "notes.tmp.1")  # not ours
  open(other, "wb").write(b"x")
  ckpt.save(d, _params(), step=1, keep=2)
  assert not os.path.exists(stale)
  assert os.path.exists(live) and os.path.exists(other)
  assert [s for s, _ in ckpt.all_checkpoints(d)] == [1]


def test_a_killed_save_really_leaves_a_temporary_that_is_then_cleaned(tmp_path):
  """SIGKILL a writer mid-save (it stops inside np.savez), then save again."""
  d = str(tmp_path)
  code = ("import os, signal, numpy as np\n"
          "from ucag_jax.train import checkpoint as c\n"
          "orig = np.savez\n"
          "def dying(f, **kw):\n"
          "  f.write(b'half')\n"
          "  f.flush()\n"
          "  os.kill(os.getpid(), signal.SIGKILL)\n"
          "np.savez = dying\n"
          f"c.save({d!r}, {{'w': np.zeros(3, np.float32)}}, step=5)\n")
  r = subprocess.run([sys.executable, "-c", code], env={**os.environ, "JAX_PLATFORMS": "cpu"})
  assert r.returncode == -9
  left = [n for n in os.listdir(d) if ".tmp." in n]
  assert len(left) == 1
  ckpt.save(d, _params(), step=6)
  assert [n for n in os.listdir(d) if ".tmp." in n] == []
  assert ckpt.restore(d).step == 6


def test_good_checkpoints_still_load(tmp_path):
  path = _save(tmp_path)
  ck = ckpt.restore(path)
  np.testing.assert_array_equal(ck.params["w"], _params()["w"])
  meta = ckpt.read_meta(path)
  assert meta["step"] == 1


def test_eval_load_checkpoint_errors_are_checkpoint_errors(tmp_path):
  from ucag_jax.eval import policies
  path = ckpt.save(str(tmp_path / "a"), _params(), step=1, keep=None)  # no policy config saved
  with pytest.raises(ckpt.CheckpointError, match="stores no policy config"):
    policies.load_checkpoint(path)
  path = ckpt.save(str(tmp_path / "b"), _params(), step=1, keep=None, config={"policy": {"horizon": "x" * 3}})
  with pytest.raises(ckpt.CheckpointError, match="step_00000001.npz"):
    policies.load_checkpoint(path)
  _patch_central(path, "params/w.npy", 10, "<H", 99)
  with pytest.raises(ckpt.CheckpointError, match="step_00000001.npz"):
    policies.load_checkpoint(path)
