"""client= / executor= on the public functions: the in-process bits, in input order.

Each case runs in this process, on a spawned ProcessPoolExecutor and on a
real two-process Dask LocalCluster on 127.0.0.1, and compares results (and
the files written, as XTC/CSV bytes) with the in-process call. Kept small:
the numba kernels load once per worker process, the work itself is short.
"""

from __future__ import annotations

import multiprocessing
import pickle
import shutil
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from conftest import load_quietly, loopback_cluster  # isort: skip

import torsionkit as tk
from torsionkit.batch import TasksFailed, run_tasks
from torsionkit.errors import InputError

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def pool():
    # Spawned, not forked: this process has numba's thread pool running.
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as executor:
        yield executor


@pytest.fixture(scope="module")
def client():
    cluster = loopback_cluster()
    client = distributed.Client(cluster, set_as_default=False)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(params=["pool", "dask"])
def backend(request) -> dict:
    if request.param == "pool":
        return {"executor": request.getfixturevalue("pool")}
    return {"client": request.getfixturevalue("client")}


def _inputs(folder, data_dir, bad: bool = True) -> list[str]:
    """Three copies of the 81-atom adk4.dcd (with adk4.psf) and, second, a truncated one."""
    folder.mkdir()
    paths = []
    for name in ("a", "bad", "b", "c") if bad else ("a", "b", "c"):
        target = folder / f"{name}.dcd"
        data = (data_dir / "adk4.dcd").read_bytes()
        target.write_bytes(data[:300] if name == "bad" else data)
        paths.append(str(target))
    return paths


def _files(folder) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_prep_each_writes_the_in_process_files_in_input_order(tmp_path, data_dir, backend):
    paths = _inputs(tmp_path / "in", data_dir)
    options = dict(top=str(data_dir / "adk4.psf"), superpose="name CA", strip_hydrogens=True)
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir(), there.mkdir()
    ref = tk.prep(paths, str(here / "{stem}.xtc"), each=True, **options)
    got = tk.prep(
        paths, str(there / "{stem}.xtc"), each=True, tasks_per_call=2, **backend, **options
    )
    for summary in (ref, got):
        assert (summary.n_done, summary.n_failed) == (3, 1)
        assert [f.index for f in summary.failures] == [1] and "bad.dcd" in summary.failures[0].title
        assert summary.results[1] is None
        assert [r.n_frames_out for r in summary.results if r] == [10, 10, 10]
    assert _files(here) == _files(there) and sorted(_files(here)) == ["a.xtc", "b.xtc", "c.xtc"]
    # Each input's file is the single-file prep of it.
    tk.prep(paths[2], str(tmp_path / "alone.xtc"), **options)
    assert (tmp_path / "alone.xtc").read_bytes() == (here / "b.xtc").read_bytes()


def test_dihedral_tables_each_are_the_in_process_tables(tmp_path, data_dir, backend):
    paths = _inputs(tmp_path / "in", data_dir, bad=False)
    options = dict(top=str(data_dir / "adk4.psf"), named="phi,psi")
    ref = tk.dihedral_table(paths, each=True, **options)
    out = tmp_path / "tables"
    out.mkdir()
    got = tk.dihedral_table(paths, str(out / "{index}_{stem}.csv"), each=True, **backend, **options)
    assert ref.ok and got.ok
    for a, b in zip(ref.results, got.results, strict=True):
        assert a.labels == b.labels and np.array_equal(a.frames, b.frames)
        assert a.angles.tobytes() == b.angles.tobytes()
    single = tk.dihedral_table(paths[1], str(tmp_path / "one.csv"), **options)
    assert single.angles.tobytes() == got.results[1].angles.tobytes()
    assert (out / "1_b.csv").read_bytes() == (tmp_path / "one.csv").read_bytes()


def _frames(data_dir):
    """Three conformers of the dipeptide (its first rotatable torsion set to three values)."""
    frame = load_quietly(str(data_dir / "dipeptide.pdb"))
    mol = tk.Molecule.from_trajectory(frame)
    quartet = mol.rotatable_torsions().quartets[0]
    starts = [tk.set_dihedral(frame, quartet, angle) for angle in (-60.0, 60.0, 180.0)]
    return starts[0].join(starts[1:]), mol


def test_scan_each_frame_is_the_single_scan_with_its_child_seed(data_dir, backend):
    frames, mol = _frames(data_dir)
    psi = mol.rotatable_torsions().quartets[1]
    options = dict(spacing=90, relax=True, n_sweeps=3, max_iterations=2, molecule=mol, seed=5)
    ref = tk.scan(frames, psi, each=True, **options)
    got = tk.scan(frames, psi, each=True, tasks_per_call=2, **backend, **options)
    assert ref.ok and got.ok and len(got.results) == 3
    children = np.random.SeedSequence(5).spawn(3)
    for i, (a, b) in enumerate(zip(ref.results, got.results, strict=True)):
        assert a.energies.tobytes() == b.energies.tobytes()
        assert a.trajectory.xyz.tobytes() == b.trajectory.xyz.tobytes()
        alone = tk.scan(frames[i], psi, **{**options, "seed": children[i]})
        assert alone.energies.tobytes() == a.energies.tobytes()
    with pytest.raises(InputError, match="each=True"):
        tk.scan(frames[0], psi, **backend)


def test_scan_each_checks_its_arguments_once_before_any_task(data_dir):
    # A bad argument is one error for the call, not one failed task per frame;
    # a frame's own coordinates still fail its task only.
    frames, mol = _frames(data_dir)
    psi = mol.rotatable_torsions().quartets[1]
    with pytest.raises(InputError, match="divide 360"):
        tk.scan(frames, psi, spacing=7, each=True)
    with pytest.raises(InputError, match="n_sweeps"):
        tk.scan(frames, psi, spacing=90, relax=True, n_sweeps=-1, each=True)
    with pytest.raises(InputError, match="relaxed scans only"):
        tk.scan(frames, psi, spacing=90, energy_upper_limit=10.0, each=True)
    bad = frames[:]
    bad.xyz[1, 0] = np.nan
    summary = tk.scan(bad, psi, spacing=90, each=True)
    assert [f.index for f in summary.failures] == [1]
    assert summary.results[0] is not None and summary.results[2] is not None


def _sampler(data_dir, seed=3):
    frame = load_quietly(str(data_dir / "ligands" / "aspirin.pdb"))
    return tk.MonteCarlo(tk.Molecule.from_trajectory(frame), seed=seed), frame


def _same_run(a, b) -> None:
    assert a.energies.tobytes() == b.energies.tobytes()
    assert a.trajectory.xyz.tobytes() == b.trajectory.xyz.tobytes()
    assert (a.acceptance, a.step, a.n_steps) == (b.acceptance, b.step, b.n_steps)


def test_monte_carlo_chains_as_tasks_are_the_in_process_chains(tmp_path, data_dir, backend):
    run = dict(n_steps=1500, stride=150, equilibrate=500, progress=False)
    mc, frame = _sampler(data_dir)
    ref = mc.run(frame, n_chains=3, **run)
    mc, frame = _sampler(data_dir)
    got = mc.run(frame, n_chains=3, **backend, **run)
    assert len(got) == 3
    for a, b in zip(ref, got, strict=True):
        _same_run(a, b)
    # One chain: the plain run, and the sampler's generator advances as in-process.
    here, _ = _sampler(data_dir)
    there, _ = _sampler(data_dir)
    _same_run(here.run(frame, **run), there.run(frame, **backend, **run))
    _same_run(here.run(frame, **run), there.run(frame, **run))
    # Outputs are written by the workers, one per chain.
    mc, _ = _sampler(data_dir)
    out = mc.run(frame, n_chains=2, output=str(tmp_path / "c{chain}.xtc"), **backend, **run)
    assert [r.path.name for r in out] == ["c0.xtc", "c1.xtc"]
    assert load_quietly(str(tmp_path / "c1.xtc"), top=frame.topology).n_frames == 10


def test_monte_carlo_refuses_what_cannot_run_on_workers(data_dir, pool):
    mc, frame = _sampler(data_dir)
    with pytest.raises(InputError, match="reporters"):
        mc.run(frame, n_steps=100, executor=pool, reporters=[object()], progress=False)
    with pytest.raises(InputError, match="not both"):
        mc.run(frame, n_steps=100, executor=pool, client=object(), progress=False)
    with pytest.raises(InputError, match="chain"):
        mc.run(frame, n_steps=100, n_chains=2, output="x.xtc", executor=pool, progress=False)


def echo(payload, context):
    if payload == "poison":
        raise ValueError("poisoned record")
    return payload, context.shared["tag"], int(context.rng().integers(0, 2**62))


def test_grouped_tasks_keep_their_own_seed_failure_and_order(backend, tmp_path):
    items = [f"m{i}" for i in range(7)]
    items[3] = "poison"
    shared = {"tag": "t"}  # sent once per worker, read as context.shared
    ref = run_tasks(echo, items, seed=9, shared=shared)
    for per_call in (1, 3):
        got = run_tasks(echo, items, seed=9, shared=shared, tasks_per_call=per_call, **backend)
        assert pickle.dumps(got.results) == pickle.dumps(ref.results)
        assert [f.index for f in got.failures] == [3] and got.n_done == 6
    # Resume is task by task inside a group.
    work = tmp_path / "work"
    first = run_tasks(echo, items[:4], seed=9, shared=shared, tasks_per_call=3, workdir=work)
    again = run_tasks(echo, items, seed=9, shared=shared, tasks_per_call=3, workdir=work)
    assert first.n_done == 3 and again.n_resumed == 3
    assert pickle.dumps(again.results) == pickle.dumps(ref.results)


def test_a_failed_chain_is_reported(data_dir, pool, monkeypatch):
    mc, frame = _sampler(data_dir)
    monkeypatch.setattr(mc, "forcefield", None)  # every chain fails on its worker
    with pytest.raises(TasksFailed, match="2 of 2 chains failed"):
        mc.run(frame, n_steps=100, n_chains=2, executor=pool, progress=False)


def test_client_without_each_is_refused(tmp_path, data_dir, pool):
    paths = _inputs(tmp_path / "in", data_dir, bad=False)
    with pytest.raises(InputError, match="each=True"):
        tk.prep(paths, str(tmp_path / "x.xtc"), top=str(data_dir / "adk4.psf"), executor=pool)
    with pytest.raises(InputError, match="pattern"):
        tk.prep(paths, str(tmp_path / "x.xtc"), top=str(data_dir / "adk4.psf"), each=True)
    shutil.rmtree(tmp_path / "in")


def test_relative_paths_are_the_callers_not_the_workers(tmp_path, data_dir, monkeypatch):
    """Workers in another directory (a cluster's) read and write the caller's relative paths."""
    import os

    elsewhere, here = tmp_path / "elsewhere", tmp_path / "here"
    elsewhere.mkdir(), here.mkdir()
    for name in ("adk4.dcd", "adk4.psf"):
        shutil.copyfile(data_dir / name, here / name)
    monkeypatch.chdir(here)
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=spawn, initializer=os.chdir,
                             initargs=(str(elsewhere),)) as executor:  # fmt: skip
        summary = tk.prep(["adk4.dcd"], "p_{stem}.xtc", top="adk4.psf", each=True,
                          executor=executor)  # fmt: skip
        assert summary.ok
        table = tk.dihedral_table(["adk4.dcd"], "t_{stem}.csv", top="adk4.psf",
                                  named="phi", each=True, executor=executor)  # fmt: skip
        assert table.ok
        mc, frame = _sampler(data_dir)
        mc.run(frame, n_steps=300, stride=150, n_chains=2, output="c{chain}.xtc",
               log="l{chain}.csv", progress=False, executor=executor)  # fmt: skip
    written = ["adk4.dcd", "adk4.psf", "c0.xtc", "c1.xtc", "l0.csv", "l1.csv", "p_adk4.xtc",
               "t_adk4.csv"]  # fmt: skip
    assert sorted(p.name for p in here.iterdir()) == written
    assert list(elsewhere.iterdir()) == []
