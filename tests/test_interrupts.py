"""Interrupts and checkpoints: Ctrl-C at any moment, SIGTERM, SIGKILL, damaged checkpoints."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
import zipfile

import mdtraj as md
import numpy as np
import pytest

from torsionkit import config
from torsionkit.forcefield import ForceField
from torsionkit.sampling import MonteCarlo, load_checkpoint, save_checkpoint
from torsionkit.topology import Molecule

from conftest import DATA  # isort: skip

DIPEPTIDE = DATA / "dipeptide.pdb"
N_STEPS, STRIDE = 4_000, 20


@pytest.fixture(scope="module")
def system():
    traj = md.load(str(DIPEPTIDE))
    mol = Molecule.from_trajectory(traj)
    return traj, mol, ForceField.steric(mol)


@pytest.fixture(scope="module")
def full_run(system):
    traj, mol, ff = system
    return MonteCarlo(mol, ff, seed=5).run(traj, N_STEPS, stride=STRIDE, progress=False)


@pytest.fixture
def small_chunks(monkeypatch):
    monkeypatch.setattr(config, "MC_MAX_CHUNK_STEPS", 100)


def _interrupt_after(seconds: float) -> threading.Timer:
    return threading.Timer(seconds, os.kill, (os.getpid(), signal.SIGINT))


def test_ctrl_c_at_random_moments_then_restart_joins_the_uninterrupted_run(
    system, full_run, small_chunks, tmp_path
):
    traj, mol, ff = system
    rng = random.Random(0)
    # One uninterrupted run takes ~this long with these chunks; interrupts land inside it.
    start = time.perf_counter()
    MonteCarlo(mol, ff, seed=5).run(traj, N_STEPS, stride=STRIDE, progress=False)
    span = time.perf_counter() - start
    interrupted = 0
    for trial in range(50):
        folder = tmp_path / f"t{trial}"
        folder.mkdir()
        out, ck = folder / "part.dcd", folder / "state.npz"
        timer = _interrupt_after(rng.uniform(0.0, span))
        try:
            try:
                timer.start()  # inside the try: an early signal can land in start()
                MonteCarlo(mol, ff, seed=5).run(
                    traj, N_STEPS, stride=STRIDE, output=out, checkpoint=ck, progress=False
                )
            finally:
                timer.cancel()
                timer.join()
                time.sleep(0.02)  # a signal sent as the run ended lands here, not later
        except KeyboardInterrupt:
            interrupted += 1
        assert [p.name for p in folder.iterdir() if p.name.startswith(".")] == []
        if not ck.exists():  # interrupted before the first checkpoint: start again
            assert not out.exists() or md.load(str(out), top=traj.topology).n_frames == 0
            continue
        done = load_checkpoint(ck)["step"]
        part = md.load(str(out), top=traj.topology)
        assert part.n_frames == done // STRIDE, f"trial {trial}: output and checkpoint disagree"
        # DCD stores Angstrom in float32: the frames read back to that precision
        np.testing.assert_allclose(part.xyz, full_run.trajectory.xyz[: part.n_frames], atol=1e-5)
        if done == N_STEPS:
            continue
        rest = MonteCarlo(mol, ff, seed=99).run(
            None, N_STEPS, stride=STRIDE, restart=ck, progress=False
        )
        np.testing.assert_array_equal(rest.steps, full_run.steps[part.n_frames :])
        np.testing.assert_array_equal(rest.trajectory.xyz, full_run.trajectory.xyz[part.n_frames :])
    assert interrupted >= 25, "the interrupts mostly missed the runs"


def _sample_cmd(folder, *extra):
    return [sys.executable, "-m", "torsionkit.cli", "sample", str(DIPEPTIDE), "-o", "s.dcd",
            "--seed", "3", "--stride", "100", "--no-progress", *extra]  # fmt: skip


def _wait_for(path, proc, timeout=120.0):
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.05)
    time.sleep(0.3)


def test_sigterm_is_handled_like_ctrl_c(tmp_path):
    cmd = _sample_cmd(tmp_path, "--steps", "100000000", "--checkpoint", "ck.npz")
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    _wait_for(tmp_path / "ck.npz", proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    done = load_checkpoint(tmp_path / "ck.npz")["step"]
    frames = md.load(str(tmp_path / "s.dcd"), top=str(DIPEPTIDE)).n_frames
    assert frames == done // 100
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.npz", "s.dcd"]


def test_sigkill_then_rerun_cleans_up_and_restart_continues(tmp_path):
    cmd = _sample_cmd(tmp_path, "--steps", "100000000", "--checkpoint", "ck.npz")
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for(tmp_path / "ck.npz", proc)
    proc.kill()
    proc.communicate(timeout=60)
    done = load_checkpoint(tmp_path / "ck.npz")["step"]
    restart = subprocess.run(
        _sample_cmd(tmp_path, "--steps", str(done + 2_000), "--restart", "ck.npz"),
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert restart.returncode == 0, restart.stderr
    assert md.load(str(tmp_path / "s.dcd"), top=str(DIPEPTIDE)).n_frames == 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.npz", "s.dcd"]


# ------------------------------------------------------------------ checkpoints


@pytest.fixture(scope="module")
def checkpoint(system, tmp_path_factory):
    traj, mol, ff = system
    path = tmp_path_factory.mktemp("ck") / "state.npz"
    MonteCarlo(mol, ff, seed=1).run(traj, 1_000, stride=100, checkpoint=path, progress=False)
    return path


def _resave(source, target, **changes):
    with np.load(source) as data:
        arrays = {k: data[k] for k in data.files if k not in ("checksum", "format_version")}
    state = arrays.pop("rng_state")
    arrays.update(changes)
    rng = np.random.default_rng()
    rng.bit_generator.state = __import__("json").loads(str(state))
    save_checkpoint(target, rng, **arrays)


def _restart(system, path, n_steps=2_000):
    _, mol, ff = system
    return MonteCarlo(mol, ff, seed=0).run(None, n_steps, stride=100, restart=path,
                                           progress=False)  # fmt: skip


@pytest.mark.parametrize("given", ["ck.npz", "ck"])
def test_a_restart_removes_the_temporary_a_killed_run_left_beside_its_checkpoint(
    system, checkpoint, tmp_path, given
):
    # The temporary of a run killed (SIGKILL) while it rewrote the checkpoint,
    # by the name atomic output gives it; and one of a run still alive.
    path = tmp_path / "ck.npz"
    path.write_bytes(checkpoint.read_bytes())
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    dead = tmp_path / f".ck.npz.tktmp-{int(gone.stdout)}-0123abcd.npz"
    dead.write_bytes(checkpoint.read_bytes()[:100])
    alive = tmp_path / f".ck.npz.tktmp-{os.getppid()}-4567cdef.npz"
    alive.write_bytes(b"")
    result = _restart(system, tmp_path / given)  # "ck": the file numpy names ck.npz
    assert result.n_steps == 2_000
    assert not dead.exists()
    assert alive.exists()


@pytest.mark.parametrize("damage", ["truncate", "empty", "flip", "not-zip"])
def test_damaged_checkpoint_is_refused_with_the_reason(system, checkpoint, tmp_path, damage):
    data = checkpoint.read_bytes()
    bad = tmp_path / "bad.npz"
    if damage == "truncate":
        bad.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        bad.write_bytes(b"")
    elif damage == "flip":
        flipped = bytearray(data)
        with zipfile.ZipFile(checkpoint) as z:
            info = z.getinfo("xyz.npy")
        at = info.header_offset + 30 + len(info.filename) + 200  # inside the stored array
        flipped[at] ^= 0x10
        bad.write_bytes(bytes(flipped))
    else:
        bad.write_bytes(b"step,energy\n1,2\n")
    with pytest.raises(ValueError, match=r"checkpoint .* (damaged|not)"):
        _restart(system, bad)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(xyz=np.full((1, 22, 3), np.nan)), "non-finite coordinates"),
        (dict(step=np.int64(-5)), "impossible step count"),
        (dict(step=np.int64(2**62)), "impossible step count"),
        (dict(scale=np.float64(0.0)), "impossible step scale"),
        (dict(scale=np.float64(np.nan)), "impossible step scale"),
        (dict(fingerprint=np.array("0" * 64)), "belongs to another run"),
    ],
)
def test_impossible_or_foreign_checkpoint_is_refused(system, checkpoint, tmp_path, change, message):
    bad = tmp_path / "bad.npz"
    _resave(checkpoint, bad, **change)
    with pytest.raises(ValueError, match=message):
        _restart(system, bad)


def test_checkpoint_missing_a_key_is_refused(system, checkpoint, tmp_path):
    bad = tmp_path / "bad.npz"
    with np.load(checkpoint) as data:
        arrays = {k: data[k] for k in data.files if k not in ("checksum", "format_version")}
    rng = np.random.default_rng()
    rng.bit_generator.state = __import__("json").loads(str(arrays.pop("rng_state")))
    del arrays["scale"]
    save_checkpoint(bad, rng, **arrays)
    with pytest.raises(ValueError, match="lacks scale"):
        _restart(system, bad)


def test_checkpoint_of_another_temperature_is_refused(system, checkpoint):
    _, mol, ff = system
    with pytest.raises(ValueError, match="temperatures"):
        MonteCarlo(mol, ff, temperature=350.0).run(None, 2_000, 100, restart=checkpoint,
                                                   progress=False)  # fmt: skip


def test_restart_with_no_steps_left_is_refused(system, checkpoint):
    with pytest.raises(ValueError, match="nothing is left to do"):
        _restart(system, checkpoint, n_steps=1_000)


def test_coincident_axis_atoms_are_refused_by_name(system):
    traj, mol, ff = system
    xyz = traj.xyz[0].astype(np.float64)
    xyz[8] = xyz[6]  # N and CA of the alanine on top of each other
    with pytest.raises(ValueError, match=r"atoms 6 \(N, ALA2\) and 8 \(CA, ALA2\) coincide"):
        MonteCarlo(mol, ff, seed=0).run(xyz, 100, stride=10, progress=False)


def test_full_disk_keeps_the_last_checkpoint_and_leaves_no_partial_output(
    system, small_chunks, tmp_path, monkeypatch
):
    from torsionkit.io.writer import ChunkWriter

    traj, mol, ff = system
    real_write, calls = ChunkWriter.write_xyz, []

    def write_xyz(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return real_write(self, *args, **kwargs)

    monkeypatch.setattr(ChunkWriter, "write_xyz", write_xyz)
    out, ck = tmp_path / "s.dcd", tmp_path / "ck.npz"
    with pytest.raises(OSError, match="No space left"):
        MonteCarlo(mol, ff, seed=5).run(
            traj, N_STEPS, stride=STRIDE, output=out, checkpoint=ck, progress=False
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.npz"]
    assert load_checkpoint(ck)["step"] == 2 * 100  # the two chunks written before the failure


# The console script's own lines (``from torsionkit.cli import main``; ``sys.exit(main())``),
# after a mark on stdout once the interpreter itself has started: its start-up
# (site, .pth files) is Python's, before any torsionkit code can run.
_ENTRY = (
    "import sys; sys.stdout.write('started\\n'); sys.stdout.flush(); sys.argv[0] = 'torsionkit'\n"
    "from torsionkit.cli import main\n"
    "sys.exit(main())\n"
)


def test_the_command_takes_its_signals_before_it_imports_anything():
    """Only what the interpreter has loaded comes before the one-line handler."""
    code = (
        "import builtins, sys, _signal\n"
        "sys.argv[0] = 'torsionkit'\n"
        "real, before = builtins.__import__, []\n"
        "def spy(name, *args, **kwargs):\n"
        "    if _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler and (\n"
        "            name not in sys.modules):  # a module loaded, not one looked up\n"
        "        before.append(name)\n"
        "    return real(name, *args, **kwargs)\n"
        "builtins.__import__ = spy\n"
        "import torsionkit.cli\n"
        "print(sorted(set(before)))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True)  # fmt: skip
    assert set(eval(done.stdout)) <= {"torsionkit.cli", "torsionkit", "__future__"}


def test_ctrl_c_or_sigterm_at_any_moment_of_start_up_is_one_line_and_exit_130(tmp_path):
    """Signals at random moments while the command imports, parses, compiles and samples."""
    rng = random.Random(11)
    outcomes = []
    for trial in range(20):
        folder = tmp_path / f"t{trial}"
        folder.mkdir()
        sig = signal.SIGTERM if trial % 4 == 3 else signal.SIGINT
        # ~2 s of sampling after the start-up: most signals land before the end
        # even when the kernels load from the cache in a fraction of a second.
        argv = [sys.executable, "-c", _ENTRY, "sample", str(DIPEPTIDE), "-o", "s.dcd",
                "--steps", "2000000", "--stride", "500000", "--no-progress"]  # fmt: skip
        proc = subprocess.Popen(argv, cwd=folder, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)  # fmt: skip
        assert proc.stdout.readline() == "started\n"
        time.sleep(rng.uniform(0.0, 1.5))
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=300)
        outcomes.append(proc.returncode)
        assert "Traceback" not in err and "internal error" not in err, err
        if proc.returncode == -sig:
            # Python's finalisation restores the default handlers: a signal in its
            # last moments, after the command returned, ends the process silently.
            assert err == "" and md.load(str(folder / "s.dcd"), top=str(DIPEPTIDE)).n_frames == 4
        else:
            assert proc.returncode in (0, 130), (trial, sig, proc.returncode, err)
        lines = [ln for ln in err.splitlines() if ": note: compiling" not in ln]
        if proc.returncode == 130:
            assert len(lines) == 1 and "interrupted" in lines[0], err
            assert ("by SIGTERM" in lines[0]) == (sig == signal.SIGTERM), err
        # nothing half-written: the output exists whole (a Ctrl-C after frames) or not at all
        assert [p.name for p in folder.iterdir()] in ([], ["s.dcd"])
        if (folder / "s.dcd").exists():
            assert md.load(str(folder / "s.dcd"), top=str(DIPEPTIDE)).n_frames > 0
    assert outcomes.count(130) >= 10, outcomes


# --------------------------------------------- the outputs of a run, one group


def _group_run(system, tmp_path, **kwargs):
    traj, mol, ff = system
    return MonteCarlo(mol, ff, seed=5).run(
        traj, 400, stride=STRIDE, output=tmp_path / "s.dcd", log=tmp_path / "s.csv",
        checkpoint=tmp_path / "ck.npz", progress=False, **kwargs,
    )  # fmt: skip


@pytest.mark.parametrize("existing", [False, True])
@pytest.mark.parametrize("where", ["first-rename", "second-rename", "log-close"])
def test_trajectory_and_log_of_a_run_appear_together_or_not_at_all(
    system, tmp_path, monkeypatch, where, existing
):
    import torsionkit.io.atomic as atomic
    from torsionkit.sampling.reporters import CSVLog

    if existing:
        (tmp_path / "s.dcd").write_bytes(b"old trajectory")
        (tmp_path / "s.csv").write_text("old log")
    real_replace, renames = os.replace, []

    def replace(src, dst):
        if str(dst).endswith((".dcd", ".csv")) and "-old" not in str(src):
            renames.append(dst)
            if len(renames) == {"first-rename": 1, "second-rename": 2}.get(where):
                raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    def close(self, complete=True):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(atomic.os, "replace", replace)
    if where == "log-close":
        monkeypatch.setattr(CSVLog, "close", close)
    with pytest.raises(OSError):
        _group_run(system, tmp_path)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == (["ck.npz", "s.csv", "s.dcd"] if existing else ["ck.npz"])
    if existing:
        assert (tmp_path / "s.dcd").read_bytes() == b"old trajectory"
        assert (tmp_path / "s.csv").read_text() == "old log"


def test_trajectory_log_and_checkpoint_agree_after_ctrl_c_in_the_commit(
    system, tmp_path, monkeypatch
):
    import torsionkit.io.atomic as atomic

    real_replace = os.replace

    def replace(src, dst):
        if str(dst).endswith(".dcd"):  # the final commit, between its two renames
            os.kill(os.getpid(), signal.SIGINT)
        return real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        _group_run(system, tmp_path)
    frames = md.load(str(tmp_path / "s.dcd"), top=str(DIPEPTIDE)).n_frames
    rows = (tmp_path / "s.csv").read_text().splitlines()[1:]
    assert frames == len(rows) == load_checkpoint(tmp_path / "ck.npz")["step"] // STRIDE == 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.npz", "s.csv", "s.dcd"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_inside_a_finaliser_is_raised_after_it_not_printed_and_lost(sig, monkeypatch):
    """Python would print "Exception ignored in ... __del__" and run on (the import
    system's module-lock callbacks are such finalisers)."""
    from torsionkit.interrupts import sigterm_as_interrupt

    reported = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: reported.append(u.exc_type))

    class Signals:
        def __del__(self):
            signal.raise_signal(sig)  # its handler runs here, inside the finaliser

    class Fails:
        def __del__(self):
            raise ValueError("not an interrupt")

    reached = []
    with pytest.raises(KeyboardInterrupt) as caught, sigterm_as_interrupt():
        Fails()
        Signals()
        start = time.monotonic()
        time.sleep(60.0)  # a wait, which the interrupt sent again ends
        reached.append(True)
    assert time.monotonic() - start < 30.0
    assert str(caught.value) == ("SIGTERM" if sig == signal.SIGTERM else "")
    assert reached == [] and reported == [ValueError]  # other errors still reported
    assert sys.unraisablehook is not None and sys.unraisablehook.__name__ == "<lambda>"


def test_ctrl_c_while_numba_compiles_is_held_until_the_compile_ends(tmp_path):
    """A KeyboardInterrupt raised inside LLVM's callbacks would be printed and lost."""
    code = (
        "import os, signal, threading, sys\n"
        "from numba import njit\n"
        "from torsionkit.interrupts import held_while_compiling\n"
        "def f(x):\n"
        "    s = 0.0\n"
        "    for i in range(x.shape[0]):\n"
        "        s += x[i] ** 1.5 + (x[i] * 2.0) ** 0.5\n"
        "    return s\n"
        "import numpy as np\n"
        "from numba.core import event\n"
        "class L(event.Listener):  # Ctrl-C as the compile starts\n"
        "    def on_start(self, ev):\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "        print('still compiling', flush=True)  # not interrupted here\n"
        "    def on_end(self, ev): pass\n"
        "with held_while_compiling():\n"
        "    event.register('numba:compile', L())\n"
        "    try:\n"
        "        njit(f)(np.ones(3))\n"
        "    except KeyboardInterrupt:\n"
        "        print('interrupted after the compile', flush=True)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["still compiling", "interrupted after the compile"], (
        done.stdout
    )
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr
