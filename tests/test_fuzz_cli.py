"""A few dozen fuzzed command lines: exit 0 or a one-line exit 2, nothing left, nothing changed.

The cases and the contract are those of ``tests/fuzz_cli.py``; the long run
by hand is ``python tests/fuzz_cli.py --n 2000``.
"""

from __future__ import annotations

import sys

import pytest

import fuzz_cli

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="forks a child per case")

BAD = ("traceback", "noisy", "hang", "leftover", "input-changed", "corrupt")


def test_fuzzed_command_lines_meet_the_bad_input_contract():
    outcomes = fuzz_cli.campaign_in_fresh_process(48, seed=1)
    kinds = {o["kind"] for o in outcomes}
    assert "clean" in kinds, "the fuzz made no bad input at all"
    bad = [o for o in outcomes if o["kind"] in BAD]
    report = "\n".join(
        f"[{o['kind']}] {o['name']}: exit {o['code']} {o['detail']} | "
        + (o["stderr"].strip().splitlines() or [""])[-1][:200]
        for o in bad
    )
    assert not bad, f"{len(bad)} of {len(outcomes)} cases broke the contract:\n{report}"


# ------------------------------------------- one test per class the long run found


@pytest.fixture
def work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _clean_error(capsys, argv, needle):
    from torsionkit.cli import main

    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip() and ": note: " not in ln]
    assert len(lines) == 1 and needle in lines[0], err


@pytest.mark.parametrize("tail", ["CONECT ", "CONECT    "])
@pytest.mark.parametrize("command", ["torsions", "conformers"])
def test_a_pdb_cut_inside_a_conect_record_is_one_line_naming_it(work, capsys, tail, command):
    # --n 2000 --seed 7, case 1023: mdtraj's IndexError on "CONECT" with no atom serial
    text = (fuzz_cli.DATA / "dipeptide.pdb").read_text()
    cut = text[: text.index("CONECT")] + tail
    (work / "in.pdb").write_text(cut)
    before = sorted(p.name for p in work.iterdir())
    argv = [command, "in.pdb"] + (["-o", "out.sdf", "-n", "2", "--no-progress"]
                                  if command == "conformers" else [])  # fmt: skip
    line = cut.count("\n") + 1
    _clean_error(capsys, argv, f"in.pdb, line {line}: CONECT record has no atom serial")
    assert sorted(p.name for p in work.iterdir()) == before


def test_a_last_conect_line_without_newline_reads(work, capsys):
    from torsionkit.cli import main

    text = (fuzz_cli.DATA / "dipeptide.pdb").read_text()
    (work / "in.pdb").write_text(text[: text.index("CONECT")] + "CONECT    1    2")
    assert main(["torsions", "in.pdb"]) == 0, capsys.readouterr().err


@pytest.mark.parametrize("command", ["dihedrals", "prep"])
def test_a_huge_chunk_reads_in_chunks_sized_by_memory(work, capsys, command):
    # cases 1555 and 1634: --chunk 1e12 had mdtraj allocate 62 PiB for one chunk
    from torsionkit.cli import main

    out = "out.csv" if command == "dihedrals" else "out.xtc"
    argv = [command, str(fuzz_cli.DATA / "solvated.xtc"), "--top",
            str(fuzz_cli.DATA / "solvated.pdb"), "-o", out, "--chunk", "1000000000000"]  # fmt: skip
    if command == "dihedrals":
        argv.append("--rotatable")
    assert main(argv) == 0, capsys.readouterr().err
    assert (work / out).stat().st_size > 0


@pytest.mark.parametrize("count", [8409065, 100_000])  # past the file's end, and not
def test_an_xtc_frame_header_that_would_abort_the_reader_is_refused(work, capsys, count):
    # case 1339: a flipped bit in frame 2's byte count made xdrfile abort the process
    data = bytearray((fuzz_cli.DATA / "solvated.xtc").read_bytes())
    offset = 0
    for _ in range(2):  # to frame 2: 92 header bytes, then the padded coordinates
        offset += 92 + 4 * ((int.from_bytes(data[offset + 88 : offset + 92], "big") + 3) // 4)
    data[offset + 88 : offset + 92] = count.to_bytes(4, "big")
    (work / "in.xtc").write_bytes(bytes(data))
    top = str(fuzz_cli.DATA / "solvated.pdb")
    needle = f"XTC frame 2 (at byte {offset}) is corrupt: it says its coordinates take {count}"
    _clean_error(capsys, ["torsions", "in.xtc", "--top", top], needle)
    _clean_error(capsys, ["prep", "in.xtc", "--top", top, "-o", "out.dcd"], needle)
    assert sorted(p.name for p in work.iterdir()) == ["in.xtc"]
