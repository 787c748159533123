"""Conformer searches of many SDF records: same bytes on every backend, failures, resume, TLS.

The library is a few CDK2 ligands (data/cdk2.sdf) with three records mixed
in: a truncated one (RDKit cannot parse it), a boronic acid embedded by
RDKit (MMFF94, the command's default for molecule files, cannot type boron;
the steric model, the Python default, searches it) and a 2D drawing (no z
coordinates: the search refuses it on the worker).
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import DATA, loopback_cluster  # isort: skip

from torsionkit.cli import main

distributed = pytest.importorskip("distributed")
Chem = pytest.importorskip("rdkit.Chem")

OPTIONS = ["-n", "3", "--seed", "5", "--no-progress"]
# Record numbers (from 1) of the library, and those that fail: on the command
# line (MMFF94), and in Python (steric model).
TITLES = ["ZINC03814457", "ZINC03814459", "ZINC03814460", "boronic", "flat", "ZINC00023543"]
BAD = {3: "RDKit cannot parse it", 4: "MMFF", 5: "2D"}
BAD_STERIC = {3, 5}


def _cdk2_blocks(data_dir: Path) -> list[str]:
    text = (data_dir / "cdk2.sdf").read_text()
    return [block + "$$$$\n" for block in text.split("$$$$\n") if block.strip()]


def _library(folder: Path, data_dir: Path) -> Path:
    from rdkit.Chem import AllChem

    cdk2 = _cdk2_blocks(data_dir)
    truncated = "".join(cdk2[2].splitlines(keepends=True)[:12]) + "$$$$\n"
    boronic = Chem.AddHs(Chem.MolFromSmiles("OB(O)c1ccccc1"))
    AllChem.EmbedMolecule(boronic, randomSeed=1)
    boronic.SetProp("_Name", "boronic")
    flat = Chem.MolFromSmiles("CCCCO")
    flat.SetProp("_Name", "flat")
    AllChem.Compute2DCoords(flat)
    records = [cdk2[0], cdk2[1], truncated]
    records += [Chem.MolToMolBlock(m) + "$$$$\n" for m in (boronic, flat)]
    records.append(cdk2[3])
    path = folder / "lib.sdf"
    path.write_text("".join(records))
    return path


def _run(folder: Path, library: Path, *extra) -> tuple[int, bytes]:
    out = folder / "out.sdf"
    status = main(["conformers", str(library), "-o", str(out), *OPTIONS, *extra])
    return status, out.read_bytes()


@pytest.fixture(scope="module")
def library(tmp_path_factory, data_dir) -> Path:
    return _library(tmp_path_factory.mktemp("lib"), data_dir)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, library):
    folder = tmp_path_factory.mktemp("reference")
    failures = folder / "failed.sdf"
    status, data = _run(folder, library, "--failures", str(failures))
    assert status == 1
    return data, failures.read_text(), folder


@pytest.fixture(scope="module")
def scheduler():
    cluster = loopback_cluster()
    client = distributed.Client(cluster, set_as_default=False)
    yield cluster.scheduler_address, client
    client.close()
    cluster.close()


def test_failed_records_are_reported_and_the_rest_written(reference, library, capsys):
    data, failed, folder = reference
    supplier = Chem.SDMolSupplier()
    supplier.SetData(data.decode(), removeHs=False)
    mols = list(supplier)
    assert all(m is not None for m in mols)
    sources = [int(m.GetProp("source_record")) for m in mols]
    assert sorted(set(sources)) == [1, 2, 6] and sources == sorted(sources)
    for mol in mols:
        record = int(mol.GetProp("source_record"))
        assert mol.GetProp("source_title") == TITLES[record - 1]
        assert mol.GetProp("_Name") == TITLES[record - 1]
        assert mol.GetProp("source_file") == str(library)
    ranks = [int(m.GetProp("rank")) for m in mols]
    for record in set(sources):
        mine = [i for i, s in enumerate(sources) if s == record]
        assert [ranks[i] for i in mine] == list(range(len(mine)))
        energies = [float(mols[i].GetProp("torsionkit_energy_kj_mol")) for i in mine]
        assert energies == sorted(energies)
    # The failures file holds the failed records exactly as they were in the input.
    blocks = library.read_text().split("$$$$\n")
    assert failed == "".join(blocks[i - 1] + "$$$$\n" for i in sorted(BAD))
    assert list(folder.glob(".out.sdf.torsionkit-work"))  # kept: a rerun retries those


def test_reports_name_record_title_and_reason(tmp_path, library, capsys):
    status, _ = _run(tmp_path, library)
    err = capsys.readouterr().err
    assert status == 1
    lines = [line for line in err.splitlines() if "failed:" in line]
    assert len(lines) == len(BAD)
    for line, (record, reason) in zip(lines, sorted(BAD.items()), strict=True):
        assert f"record {record} ({TITLES[record - 1]})" in line and reason in line


def test_workers_and_scheduler_write_the_same_bytes(tmp_path, library, reference, scheduler):
    data = reference[0]
    (tmp_path / "one").mkdir()
    assert _run(tmp_path / "one", library, "--workers", "1") == (1, data)
    (tmp_path / "two").mkdir()
    assert _run(tmp_path / "two", library, "--scheduler", scheduler[0]) == (1, data)


def test_python_batch_matches_single_searches(library, scheduler):
    import torsionkit as tk
    from torsionkit.batch import conformers_batch, task_seed

    here = conformers_batch(library, seed=5, n=3)
    there = conformers_batch([library], seed=5, n=3, client=scheduler[1])
    for summary in (here, there):
        reasons = [(f.index, f.reason) for f in summary.failures]
        assert [i for i, _ in reasons] == [2, 4], reasons
    for a, b in zip(here.results, there.results, strict=True):
        # Field by field: a whole pickle also encodes which equal objects are
        # one object (interned strings), which differs after a round trip.
        for name in ("trajectory", "energies", "molecule", "rmsd", "info"):
            assert pickle.dumps(getattr(a, name, None)) == pickle.dumps(getattr(b, name, None))
    # Record i is tk.conformers on that molecule with child i of SeedSequence(seed).
    root = np.random.SeedSequence(5)
    blocks = library.read_text().split("$$$$\n")
    for i, result in enumerate(here.results):
        if result is None:
            continue
        frame, molecule = tk.from_rdkit(Chem.MolFromMolBlock(blocks[i], removeHs=False))
        single = tk.conformers(frame, n=3, molecule=molecule, seed=task_seed(root, i))
        np.testing.assert_array_equal(single.trajectory.xyz, result.trajectory.xyz)
        np.testing.assert_array_equal(single.energies, result.energies)


def test_a_single_record_is_written_as_before(tmp_path, data_dir):
    one = tmp_path / "one.sdf"
    one.write_text(_cdk2_blocks(data_dir)[0])
    out = tmp_path / "confs.sdf"
    assert main(["conformers", str(one), "-o", str(out), *OPTIONS]) == 0
    mols = list(Chem.SDMolSupplier(str(out), removeHs=False))
    assert len(mols) == 3 and not mols[0].HasProp("source_record")
    assert not list(tmp_path.glob(".*torsionkit-work"))


@pytest.mark.parametrize(
    "extra, message",
    [
        (["-o", "x.pdb"], "one .sdf"),
        (["--workers", "0"], "argument --workers: must be at least 1, got 0"),
        (["--dashboard", "127.0.0.1:0"], "--dashboard is for"),
        (["-n", "0"], "argument -n: must be at least 1, got 0"),
    ],
)
def test_bad_command_lines_exit_2(tmp_path, library, capsys, extra, message):
    argv = ["conformers", str(library), "-o", str(tmp_path / "out.sdf"), *OPTIONS, *extra]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def _clean_library(folder: Path, data_dir: Path, n: int) -> Path:
    path = folder / "clean.sdf"
    path.write_text("".join(_cdk2_blocks(data_dir)[:n]))
    return path


def test_resume_after_sigkill_gives_the_uninterrupted_file(tmp_path, data_dir, capsys):
    lib = _clean_library(tmp_path, data_dir, 8)
    argv = ["conformers", str(lib), "-o", str(tmp_path / "out.sdf"), "-n", "25", "--seed", "2"]
    argv.append("--no-progress")
    process = subprocess.Popen(
        [sys.executable, "-m", "torsionkit.cli", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    results = tmp_path / ".out.sdf.torsionkit-work" / "results"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and process.poll() is None:
        if results.is_dir() and len(list(results.glob("*.pkl"))) >= 2:
            break
        time.sleep(0.02)
    assert process.poll() is None, "the batch ended before it could be killed"
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    assert not (tmp_path / "out.sdf").exists()
    done = len(list(results.glob("*.pkl")))
    assert 2 <= done < 8
    assert main(argv) == 0
    assert f"({done} from an earlier run)" in capsys.readouterr().out
    clean = tmp_path / "clean"
    clean.mkdir()
    assert main([*argv[:3], str(clean / "out.sdf"), *argv[4:]]) == 0
    assert (tmp_path / "out.sdf").read_bytes() == (clean / "out.sdf").read_bytes()
    assert not list(tmp_path.glob(".*torsionkit-work"))


def test_tls_scheduler_with_dask_security_config(tmp_path, data_dir, library, reference):
    pytest.importorskip("cryptography")
    from distributed.security import Security

    security = Security.temporary()
    files = {}
    for name in ("tls_ca_file", "tls_client_cert", "tls_client_key"):
        files[name] = tmp_path / f"{name}.pem"
        files[name].write_text(getattr(security, name))
    cluster = distributed.LocalCluster(
        n_workers=1,
        processes=True,
        threads_per_worker=1,
        host="127.0.0.1",
        protocol="tls://",
        security=security,
        dashboard_address=None,
    )
    try:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        argv = [sys.executable, "-m", "torsionkit.cli", "conformers", str(library)]
        argv += ["-o", str(tmp_path / "out.sdf"), *OPTIONS, "--scheduler", address]
        env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
        # Without certificates the client cannot talk to the scheduler: one line, exit 2.
        plain = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120)
        assert plain.returncode == 2, plain.stderr
        assert "tls" in plain.stderr.lower() and "Traceback" not in plain.stderr
        env.update(
            DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION="True",
            DASK_DISTRIBUTED__COMM__TLS__CA_FILE=str(files["tls_ca_file"]),
            DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT=str(files["tls_client_cert"]),
            DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY=str(files["tls_client_key"]),
        )
        run = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120)
        assert run.returncode == 1, run.stderr
        assert (tmp_path / "out.sdf").read_bytes() == reference[0]
    finally:
        cluster.close()


@pytest.mark.parametrize(
    ("options", "error", "message"),
    [
        ({"nn": 3}, TypeError, "unknown option nn=; the search takes n, rmsd"),
        ({"n": 0}, ValueError, "n must be at least 1, got 0"),
        ({"n": "x"}, TypeError, "n must be an integer"),
        ({"step": 0}, ValueError, r"step must be in \(0, 180\]"),
        ({"ring_starts": -1}, ValueError, "ring_starts must be 'auto' or a non-negative"),
        ({"temperatures": -5}, ValueError, r"temperatures\[0\] must be a positive number"),
        ({"temperatures": []}, ValueError, "temperatures must hold at least one"),
        ({"temperatures": [300, 300]}, ValueError, "temperatures must differ"),
    ],
)
def test_search_options_are_checked_before_any_record_runs(tmp_path, options, error, message):
    from torsionkit.batch import WorkDir, conformers_batch

    with WorkDir(tmp_path / "work") as workdir, pytest.raises(error, match=message):
        conformers_batch(DATA / "cdk2.sdf", workdir=workdir, **options)
    assert not list((tmp_path / "work").rglob("*.pkl"))
