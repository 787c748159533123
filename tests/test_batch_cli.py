"""Many inputs on the command line: same files on every backend, failures, exit codes, resume.

Trajectories are written as XTC: its bytes depend on the coordinates only
(DCD and PDB headers carry the date), so "the same file" is checked byte
for byte.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import loopback_cluster  # isort: skip

from torsionkit.cli import main

distributed = pytest.importorskip("distributed")

NAMES = [f"m{i}" for i in range(6)]
SAMPLE = ["--steps", "3000", "--stride", "300", "--seed", "11", "--no-progress"]


def _inputs(folder: Path, data_dir: Path, names=NAMES) -> list[str]:
    folder.mkdir(exist_ok=True)
    paths = []
    for name in names:
        target = folder / f"{name}.pdb"
        source = "truncated.pdb" if name == "bad" else "dipeptide.pdb"
        shutil.copyfile(data_dir / source, target)
        paths.append(str(target))
    return paths


def _sample(folder: Path, inputs, *extra, steps=None) -> list[str]:
    args = list(SAMPLE)
    if steps is not None:
        args[1] = str(steps)
    return [
        "sample",
        *inputs,
        "-o",
        str(folder / "out_{stem}.xtc"),
        "--log",
        str(folder / "log_{stem}.csv"),
        *args,
        *extra,
    ]


def _outputs(folder: Path) -> dict:
    """Output bytes by name (trajectories and logs)."""
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*_*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory, data_dir):
    folder = tmp_path_factory.mktemp("reference")
    assert main(_sample(folder, _inputs(folder / "in", data_dir))) == 0
    files = _outputs(folder)
    assert len(files) == 2 * len(NAMES)
    assert not list(folder.glob(".*torsionkit-work"))  # removed on success
    return files


@pytest.fixture(scope="module")
def scheduler():
    cluster = loopback_cluster()
    yield cluster.scheduler_address
    cluster.close()


def test_workers_and_scheduler_write_the_same_files(tmp_path, data_dir, reference, scheduler):
    inputs = _inputs(tmp_path / "in", data_dir)
    local = tmp_path / "local"
    local.mkdir()
    assert main(_sample(local, inputs, "--workers", "2")) == 0
    assert _outputs(local) == reference
    remote = tmp_path / "remote"
    remote.mkdir()
    assert main(_sample(remote, inputs, "--scheduler", scheduler)) == 0
    assert _outputs(remote) == reference


def test_relative_paths_on_a_scheduler_whose_workers_run_elsewhere(
    tmp_path, data_dir, reference, scheduler, monkeypatch
):
    """The cluster's workers started in another directory: the batch's paths are the caller's."""
    work = tmp_path / "work"
    work.mkdir()
    _inputs(work / "in", data_dir)
    monkeypatch.chdir(work)
    inputs = [f"in/{name}.pdb" for name in NAMES]
    argv = ["sample", *inputs, "-o", "out_{stem}.xtc", "--log", "log_{stem}.csv", *SAMPLE]
    assert main([*argv, "--scheduler", scheduler]) == 0
    assert _outputs(work) == reference
    assert not list(work.glob(".*torsionkit-work"))


def test_a_batch_stopped_while_placing_its_outputs_resumes(
    tmp_path, data_dir, reference, monkeypatch, capsys
):
    """Stopped after every task finished, with some outputs in place: the rerun completes."""
    import torsionkit.cli._batch as batch_cli

    inputs = _inputs(tmp_path / "in", data_dir)
    place = batch_cli._link_or_copy
    placed = []

    def stop_at_the_fourth(source, target):
        if len(placed) == 3:
            raise KeyboardInterrupt
        place(source, target)
        placed.append(target)

    monkeypatch.setattr(batch_cli, "_link_or_copy", stop_at_the_fourth)
    assert main(_sample(tmp_path, inputs)) == 130
    assert 0 < len(list(tmp_path.glob("*_*.*"))) < len(reference)
    monkeypatch.setattr(batch_cli, "_link_or_copy", place)
    assert main(_sample(tmp_path, inputs)) == 0
    assert f"({len(NAMES)} from an earlier run)" in capsys.readouterr().out
    assert _outputs(tmp_path) == reference
    assert not list(tmp_path.glob(".*torsionkit-work"))


def test_a_bad_input_is_reported_and_the_rest_written(tmp_path, data_dir, reference, capsys):
    names = [*NAMES[:2], "bad", *NAMES[2:]]
    inputs = _inputs(tmp_path / "in", data_dir, names)
    failures = tmp_path / "failed.txt"
    status = main(_sample(tmp_path, inputs, "--failures", str(failures)))
    assert status == 1
    err = capsys.readouterr().err
    assert f"input 3 of 7 ({inputs[2]}) failed: PDBFormatError" in err
    assert "line" in err  # the reason names the line of the truncated record
    assert failures.read_text() == f"{inputs[2]}\n"
    written = _outputs(tmp_path)
    assert "out_bad.xtc" not in written
    # The good inputs kept their places (task index), so the ones after the bad
    # record are seeded as 3..6, not as in the six-input reference: compare the
    # ones before it, and check the rest exist.
    for name in ("m0", "m1"):
        assert written[f"out_{name}.xtc"] == reference[f"out_{name}.xtc"]
    assert {f"out_{n}.xtc" for n in NAMES} <= set(written)
    # The work folder stays, so the same command retries the failed input only.
    assert list(tmp_path.glob(".out_{stem}.xtc.torsionkit-work"))


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["-o", "one.xtc"], "would be written by each"),
        (["-o", "out_{nope}.xtc"], "unknown field"),
        (["-o", "out_{stem}.qqq"], "cannot write format"),
        (["--restart", "x.npz"], "resumes by itself"),
        (["--workers", "0"], "at least 1"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
    ],
)
def test_bad_command_lines_exit_2(tmp_path, data_dir, capsys, extra, message):
    inputs = _inputs(tmp_path / "in", data_dir, NAMES[:2])
    argv = ["sample", *inputs, "-o", str(tmp_path / "out_{stem}.xtc"), *SAMPLE]
    if extra[0] == "-o":
        argv[argv.index("-o") + 1] = str(tmp_path / extra[1])
        extra = []
    assert main(argv + extra) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.glob("out_*"))


def test_dihedrals_each_is_one_table_in_input_order(tmp_path, data_dir, capsys):
    ensemble = tmp_path / "b.pdb"
    shutil.copyfile(data_dir / "nmr_ensemble.pdb", ensemble)
    other = tmp_path / "a.pdb"
    shutil.copyfile(ensemble, other)
    # The dipeptide's columns differ from the first file's: it cannot join the table.
    inputs = [str(ensemble), str(data_dir / "dipeptide.pdb"), str(other)]
    out = tmp_path / "table.csv"
    assert main(["dihedrals", *inputs, "--named", "phi", "--workers", "2", "-o", str(out)]) == 2
    assert "add --each" in capsys.readouterr().err
    argv = ["dihedrals", *inputs, "--named", "phi,psi", "--each", "--no-progress", "-o", str(out)]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "input 2 of 3" in err and "its columns differ from the first input's (column 1 is" in err
    one = tmp_path / "one.csv"
    assert main(["dihedrals", str(ensemble), "--named", "phi,psi", "-o", str(one)]) == 0
    header, *rows = one.read_text().splitlines()
    assert len(rows) == 24
    expected = ["file," + header]
    expected += [f"{ensemble},{row}" for row in rows] + [f"{other},{row}" for row in rows]
    assert out.read_text().splitlines() == expected
    # A brace that opens no field is part of a plain name, as in a single run.
    braced = tmp_path / "t{able.csv"
    argv = ["dihedrals", str(ensemble), str(other), "--named", "phi,psi", "--each",
            "--no-progress", "-o", str(braced)]  # fmt: skip
    assert main(argv) == 0
    assert braced.read_text().splitlines() == expected
    capsys.readouterr()
    typo = str(tmp_path / "out_{stem}_{x.csv")  # a pattern with a typo is not a plain name
    assert main([*argv[:-1], typo]) == 2
    assert "expected '}' before end of string" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("out_")) == []


def test_without_distributed_workers_names_the_extra(tmp_path, data_dir, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)
    inputs = _inputs(tmp_path / "in", data_dir, NAMES[:2])
    assert main(_sample(tmp_path, inputs, "--workers", "2")) == 2
    assert "pip install 'torsionkit[distributed]'" in capsys.readouterr().err


def _interrupt(tmp_path, inputs, how, *extra, group=False) -> subprocess.CompletedProcess:
    """Start the batch as a command, stop it after two finished tasks, return the run.

    With `group`, the signal goes to its whole process group, as Ctrl-C at a terminal does.
    """
    argv = [sys.executable, "-m", "torsionkit.cli", *_sample(tmp_path, inputs, *extra,
                                                              steps=60000)]  # fmt: skip
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=group)  # fmt: skip
    results = tmp_path / ".out_{stem}.xtc.torsionkit-work" / "results"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and process.poll() is None:
        if results.is_dir() and len(list(results.glob("*.pkl"))) >= 2:
            break
        time.sleep(0.05)
    assert process.poll() is None, "the batch ended before it could be interrupted"
    if group:
        os.killpg(process.pid, how)
    else:
        process.send_signal(how)
    out, err = process.communicate(timeout=60)
    return subprocess.CompletedProcess(argv, process.returncode, out, err)


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL])
def test_an_interrupted_batch_resumes_to_the_same_files(tmp_path, data_dir, how, capsys):
    inputs = _inputs(tmp_path / "in", data_dir)
    stopped = _interrupt(tmp_path, inputs, how)
    assert stopped.returncode == (130 if how == signal.SIGINT else -signal.SIGKILL)
    assert not list(tmp_path.glob("out_*"))  # nothing half-written in place
    done = len(list(tmp_path.glob(".*torsionkit-work/results/*.pkl")))
    assert 2 <= done < len(NAMES)
    assert main(_sample(tmp_path, inputs, steps=60000)) == 0
    assert f"({done} from an earlier run)" in capsys.readouterr().out
    uninterrupted = tmp_path / "clean"
    uninterrupted.mkdir()
    assert main(_sample(uninterrupted, inputs, steps=60000)) == 0
    assert _outputs(tmp_path) == _outputs(uninterrupted)
    assert not list(tmp_path.glob(".*torsionkit-work"))
    assert os.listdir(tmp_path / "in") == os.listdir(uninterrupted.parent / "in")


def test_ctrl_c_at_a_terminal_stops_a_local_cluster_batch_in_one_line(tmp_path, data_dir):
    """SIGINT to the whole process group: the workers ignore it, the command says one line."""
    inputs = _inputs(tmp_path / "in", data_dir)
    stopped = _interrupt(tmp_path, inputs, signal.SIGINT, "--workers", "2", group=True)
    assert stopped.returncode == 130
    assert stopped.stderr.splitlines()[0] == "torsionkit sample: interrupted", stopped.stderr
    assert "Traceback" not in stopped.stderr and "distributed" not in stopped.stderr


def test_prep_each_writes_what_single_runs_write(tmp_path, data_dir):
    inputs = _inputs(tmp_path / "in", data_dir, NAMES[:3])
    options = ["--select", "not element H"]
    argv = ["prep", *inputs, "--each", "--no-progress", "-o", str(tmp_path / "dry_{stem}.xtc")]
    assert main(argv + options) == 0
    for path in inputs:
        single = tmp_path / f"single_{Path(path).stem}.xtc"
        assert main(["prep", path, "-o", str(single), *options]) == 0
        assert (tmp_path / f"dry_{Path(path).stem}.xtc").read_bytes() == single.read_bytes()


def test_scan_of_many_inputs_writes_one_table_each(tmp_path, data_dir):
    inputs = _inputs(tmp_path / "in", data_dir, NAMES[:2])
    options = ["--named", "phi:2", "--spacing", "60"]
    pattern = str(tmp_path / "scan_{index}_{stem}.csv")
    assert main(["scan", *inputs, *options, "--csv", pattern, "--no-progress"]) == 0
    single = tmp_path / "single.csv"
    assert main(["scan", inputs[0], *options, "--csv", str(single)]) == 0
    # A rigid scan draws no random numbers: the batch's files are the single run's.
    for i, path in enumerate(inputs):
        written = tmp_path / f"scan_{i}_{Path(path).stem}.csv"
        assert written.read_bytes() == single.read_bytes()
