"""What a rerun of a batch may reuse, outputs checked before any task runs, Dask addresses.

Found by a user audit of the batch layer: a changed --reference was reused on
resume, an appended input recomputed every task, --failures was checked only
after the batch, a one-input pattern was written with its braces.
"""

from __future__ import annotations

import os
import shutil
import time
import warnings

import mdtraj as md
import pytest

from torsionkit.cli import main

PREP = ["--superpose", "name CA", "--select", "name CA", "--no-progress"]


def _copies(folder, source, names):
    folder.mkdir(exist_ok=True)
    paths = []
    for name in names:
        target = folder / f"{name}.pdb"
        shutil.copyfile(source, target)
        paths.append(str(target))
    return paths


def test_a_changed_reference_is_not_reused_on_resume(tmp_path, data_dir, capsys):
    inputs = _copies(tmp_path / "in", data_dir / "peptide.pdb", ["a", "b"])
    bad = tmp_path / "in" / "c.pdb"
    shutil.copyfile(data_dir / "truncated.pdb", bad)
    reference = tmp_path / "ref.pdb"
    pep = md.load(str(data_dir / "peptide.pdb"))
    pep.save(str(reference))
    out = str(tmp_path / "out" / "{stem}.pdb")
    (tmp_path / "out").mkdir()
    argv = ["prep", *inputs, str(bad), "--each", "--reference", str(reference), "-o", out, *PREP]
    assert main(argv) == 1  # c fails: the work folder keeps a and b
    # A new reference (turned 90 degrees about z) and a mended c: nothing may
    # come from the first run, whose a and b were superposed on the old one.
    turned = pep.xyz[0].copy()
    turned[:, [0, 1]] = turned[:, [1, 0]] * [-1.0, 1.0]
    md.Trajectory(turned[None], pep.topology).save(str(reference))
    os.utime(reference, ns=(time.time_ns(), time.time_ns() + 10**9))
    shutil.copyfile(data_dir / "peptide.pdb", bad)
    capsys.readouterr()
    assert main(argv) == 0
    assert "from an earlier run" not in capsys.readouterr().out
    files = [(tmp_path / "out" / f"{n}.pdb").read_bytes() for n in ("a", "b", "c")]
    assert files[0] == files[1] == files[2]


def test_an_appended_input_leaves_the_finished_tasks_to_resume(tmp_path, data_dir, capsys):
    inputs = _copies(tmp_path / "in", data_dir / "dipeptide.pdb", ["m0", "m1"])
    bad = tmp_path / "in" / "bad.pdb"
    shutil.copyfile(data_dir / "truncated.pdb", bad)
    argv = ["sample", "-o", str(tmp_path / "o_{stem}.xtc"), "--steps", "500", "--stride", "100"]
    argv += ["--seed", "3", "--no-progress"]
    assert main([argv[0], *inputs, str(bad), *argv[1:]]) == 1
    first = {n: (tmp_path / f"o_{n}.xtc").read_bytes() for n in ("m0", "m1")}
    extra = _copies(tmp_path / "in", data_dir / "dipeptide.pdb", ["m3"])
    capsys.readouterr()
    assert main([argv[0], *inputs, str(bad), *extra, *argv[1:]]) == 1
    assert "(2 from an earlier run)" in capsys.readouterr().out
    assert {n: (tmp_path / f"o_{n}.xtc").read_bytes() for n in ("m0", "m1")} == first
    assert (tmp_path / "o_m3.xtc").exists()


@pytest.mark.parametrize(
    ("failures", "message"),
    [
        ("x_a.pdb", "--failures 'x_a.pdb' is also a file of -o"),
        ("fdir", "is a directory"),
        ("nodir/f.txt", "--failures 'nodir/f.txt': output directory 'nodir' does not exist"),
        ("a.pdb", "is the same file as IN"),
    ],
)
def test_failures_is_checked_before_any_task_runs(
    tmp_path, data_dir, capsys, monkeypatch, failures, message
):
    monkeypatch.chdir(tmp_path)
    inputs = _copies(tmp_path, data_dir / "dipeptide.pdb", ["a", "b"])
    (tmp_path / "fdir").mkdir()
    before = sorted(p.name for p in tmp_path.iterdir())
    argv = ["prep", *inputs, "--each", "-o", "x_{stem}.pdb", "--failures", failures]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no output, no work folder


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--scheduler", "bogus"], "scheduler address 'bogus' is not HOST:PORT"),
        (
            ["--scheduler", "http://127.0.0.1:1"],
            "give SCHEME://HOST:PORT, SCHEME one of tcp, tls, ucx, ws, wss",
        ),
        (["--scheduler", "tcp://127.0.0.1:99999"], "is not HOST:PORT (port 0-65535)"),
        (["--workers", "1", "--dashboard", "bogus"], "dashboard 'bogus' is not HOST:PORT"),
    ],
)
def test_malformed_dask_addresses_exit_2_at_once(tmp_path, data_dir, capsys, option, message):
    pytest.importorskip("distributed")
    inputs = _copies(tmp_path, data_dir / "dipeptide.pdb", ["a", "b"])
    start = time.monotonic()
    argv = ["sample", *inputs, "-o", str(tmp_path / "{stem}.xtc"), "--steps", "100", *option]
    assert main(argv) == 2
    assert time.monotonic() - start < 20  # not Dask's 30-60 s connect timeout
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.glob("*.xtc"))


def test_a_dashboard_off_the_loopback_is_warned_about(monkeypatch):
    # Checked before Dask is imported: without it, the warning and then the
    # extra's error, and no cluster (a dashboard once served stays registered
    # in the process, and later clusters here would serve its pages).
    import sys

    from torsionkit.batch import local_cluster
    from torsionkit.errors import MissingExtraError

    monkeypatch.setitem(sys.modules, "distributed", None)
    warned = pytest.warns(UserWarning, match="0.0.0.0:8787 can be reached from other machines")
    with warned, pytest.raises(MissingExtraError), local_cluster(1, dashboard="0.0.0.0:8787"):
        pass
    # ":PORT", Dask's form for every interface, is taken (with the warning)
    with (
        pytest.warns(UserWarning, match="at :8787 can be reached"),
        pytest.raises(MissingExtraError),
        local_cluster(1, dashboard=":8787"),
    ):
        pass
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(MissingExtraError), local_cluster(1, dashboard="127.0.0.1:8787"):
            pass


def test_a_pattern_of_one_input_is_filled_in(tmp_path, data_dir, capsys, monkeypatch):
    # lib/*.pdb may match one file: it runs as that file alone would, the
    # pattern's fields filled in (not written with its braces).
    monkeypatch.chdir(tmp_path)
    (path,) = _copies(tmp_path, data_dir / "dipeptide.pdb", ["a"])
    run = ["--steps", "200", "--stride", "100", "--seed", "1", "--no-progress"]
    assert main(["sample", path, "-o", "s_{stem}.xtc", "--log", "{stem}.csv", *run]) == 0
    assert main(["sample", path, "-o", "plain.xtc", *run]) == 0
    assert (tmp_path / "s_a.xtc").read_bytes() == (tmp_path / "plain.xtc").read_bytes()
    assert main(["prep", path, "-o", "q_{index}.pdb"]) == 0
    assert main(["dihedrals", path, "--named", "phi", "-o", "h_{stem}.csv", "--plot", "h.png"]) == 0
    assert "1 torsion x 1 frame to h_a.csv and h.png" in capsys.readouterr().out
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == ["a.csv", "a.pdb", "h.png", "h_a.csv", "plain.xtc", "q_0.pdb", "s_a.xtc"]
    assert md.load("q_0.pdb").n_atoms == md.load(path).n_atoms
    # Without --each, inputs are one concatenated trajectory: a pattern is refused.
    assert main(["dihedrals", path, path, "--named", "phi", "-o", "t_{stem}.csv"]) == 2
    assert "names one file per input: add --each" in capsys.readouterr().err


def test_an_unknown_argument_names_the_subcommand(capsys, data_dir):
    assert main(["torsions", str(data_dir / "dipeptide.pdb"), "extra.pdb"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("torsionkit torsions: error: unrecognized arguments: extra.pdb")


@pytest.mark.parametrize("command", ["prep", "dihedrals", "set", "torsions"])
def test_help_gives_only_defaults_there_are(capsys, command):
    assert main([command, "--help"]) == 0
    text = capsys.readouterr().out
    assert "(default: None)" not in text and "(default: False)" not in text


def test_dask_address_forms_it_takes(tmp_path, data_dir, capsys):
    pytest.importorskip("distributed")
    inputs = _copies(tmp_path, data_dir / "dipeptide.pdb", ["a", "b"])
    argv = ["sample", *inputs, "-o", str(tmp_path / "{stem}.xtc"), "--steps", "100"]
    # inproc:// never reaches a scheduler of another process; a host is needed
    for address, message in [("inproc://x", "SCHEME one of"), ("tcp://:8786", "names no host")]:
        assert main([*argv, "--scheduler", address]) == 2
        assert message in capsys.readouterr().err
    assert not list(tmp_path.glob("*.xtc"))
