"""The command line: paths checked before any work (exit 2, one line), --version, --help of every command,
and outputs that appear whole or not at all."""
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rotorbearing import cli
from rotorbearing.outputs import atomic_write_text, staged_output

SHIPPED = Path(__file__).resolve().parents[1] / "models" / "rig_paper_synthetic"


@pytest.fixture
def no_work(monkeypatch):
    """Replace every function that starts real work by one that records the call."""
    import rotorbearing.diagnosis as diagnosis
    import rotorbearing.experiments.reproduce as reproduce
    import rotorbearing.fmus._build as build
    import rotorbearing.virtual_rig as virtual_rig

    calls = []

    def recorder(name):
        def record(*args, **kwargs):
            calls.append(name)
            raise AssertionError(f"{name} started although the arguments were bad")
        return record

    monkeypatch.setattr(build, "build_all", recorder("build_all"))
    monkeypatch.setattr(reproduce, "experiment_1", recorder("experiment_1"))
    monkeypatch.setattr(reproduce, "experiment_2", recorder("experiment_2"))
    monkeypatch.setattr(diagnosis, "diagnose", recorder("diagnose"))
    monkeypatch.setattr(virtual_rig, "generate", recorder("generate"))
    return calls


def _bad_arguments(tmp_path):
    existing_file = tmp_path / "existing.txt"
    existing_file.write_text("not a folder\n")
    return [
        ["reproduce", "--out", str(existing_file)],
        ["reproduce", "--out", str(existing_file / "sub")],
        ["reproduce", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "r1")],
        ["reproduce", "--data", str(existing_file), "--out", str(tmp_path / "r2")],
        ["diagnose", str(SHIPPED), "--out", str(existing_file)],
        ["diagnose", str(tmp_path / "missing"), "--out", str(tmp_path / "d")],
        ["virtual-rig", "--out", str(existing_file)],
        ["blind-benchmark", "--cases", "1", "--out", str(existing_file)],
        ["build", "--out", str(existing_file)],
        ["mesh-study", "--out", str(tmp_path)],
        ["bench", "experiments", "--data", str(tmp_path / "missing")],
    ]


def test_bad_paths_fail_before_any_work(tmp_path, no_work, capsys):
    for argv in _bad_arguments(tmp_path):
        before = sorted(p.name for p in tmp_path.iterdir())
        t0 = time.perf_counter()
        status = cli.main(argv)
        elapsed = time.perf_counter() - t0
        err = capsys.readouterr().err
        assert status == 2, argv
        assert elapsed < 2.0, (argv, elapsed)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"rotorbearing {argv[0]}: error: "), (argv, err)
        assert "Traceback" not in err
        assert sorted(p.name for p in tmp_path.iterdir()) == before, argv  # nothing created, no empty folder
    assert no_work == []


def test_data_contract_errors_exit_2_with_file_row_and_column(tmp_path, no_work, capsys):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(SHIPPED, bad)
    lines = (bad / "equilibrium.csv").read_text().splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[2], "abc")
    (bad / "equilibrium.csv").write_text("\n".join(lines) + "\n")
    status = cli.main(["reproduce", "--data", str(bad), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2
    assert "equilibrium.csv" in err and "row 3" in err and "'y_m'" in err
    assert not (tmp_path / "out").exists()
    assert no_work == []


def test_a_failed_reproduce_leaves_no_output_folder(tmp_path, monkeypatch):
    import rotorbearing.experiments.reproduce as reproduce
    import rotorbearing.fmus._build as build

    monkeypatch.setattr(build, "build_all", lambda *a, **k: [])

    def half_done(folder, out, mesh):
        (out / "fig6_equilibrium.png").write_bytes(b"partial")
        raise KeyboardInterrupt  # an interrupted run

    monkeypatch.setattr(reproduce, "experiment_1", half_done)
    with pytest.raises(KeyboardInterrupt):
        reproduce.reproduce(out_dir=tmp_path / "results", diagnose=False)
    assert list(tmp_path.iterdir()) == []  # neither the output folder nor the temporary one


def test_staged_output_keeps_old_results_until_the_new_ones_are_whole(tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    (out / "report.md").write_text("old")
    with pytest.raises(RuntimeError):
        with staged_output(out) as stage:
            (stage / "report.md").write_text("half")
            raise RuntimeError("failed")
    assert (out / "report.md").read_text() == "old"
    with staged_output(out) as stage:
        (stage / "sub").mkdir()
        (stage / "sub" / "a.json").write_text("{}")
        (stage / "report.md").write_text("new")
    assert (out / "report.md").read_text() == "new" and (out / "sub" / "a.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]
    atomic_write_text(out / "x.txt", "whole")
    assert sorted(p.name for p in out.iterdir()) == ["report.md", "sub", "x.txt"]


def test_version():
    from importlib.metadata import version

    proc = subprocess.run([sys.executable, "-m", "rotorbearing.cli", "--version"], capture_output=True, text=True)
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"rotorbearing {version('rotorbearing')}"


@pytest.mark.parametrize("command", [[], ["build"], ["reproduce"], ["bench"], ["mesh-study"], ["virtual-rig"],
                                     ["diagnose"], ["blind-benchmark"]])
def test_help_of_every_command(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(command + ["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith("usage: rotorbearing" + (f" {command[0]}" if command else ""))


@pytest.mark.parametrize("command", [["build"], ["reproduce"], ["bench"], ["cosim"], ["mesh-study"], ["virtual-rig"],
                                     ["diagnose"], ["blind-benchmark"]])
def test_every_option_has_help_and_shows_its_default(command):
    parser = cli._parser()
    if command[0] == "virtual-rig":
        from rotorbearing.virtual_rig import _parser as virtual_rig_parser

        sub = virtual_rig_parser()
    elif command[0] == "diagnose":
        from rotorbearing.diagnosis import diagnose_parser

        sub = diagnose_parser()
    elif command[0] == "blind-benchmark":
        from rotorbearing.diagnosis.blind import parser as blind_parser

        sub = blind_parser()
    else:
        sub = parser._subparsers._group_actions[0].choices[command[0]]
    for action in sub._actions:
        if action.dest == "help":
            continue
        assert action.help, f"{command[0]} {action.option_strings or action.dest}: no help text"
    assert isinstance(sub.formatter_class("x"), cli.FORMATTER)


def test_impossible_data_is_refused_before_any_fit(tmp_path, monkeypatch, capsys):
    """The issue's case: the last line cut inside a number (6.63e-07 m -> 6.63 m) once ran a 16-minute diagnosis."""
    import shutil

    import rotorbearing.diagnosis.decide as decide
    import rotorbearing.experiments.reproduce as reproduce

    calls = []
    monkeypatch.setattr(decide, "run_diagnosis", lambda *a, **k: calls.append("run_diagnosis"))
    monkeypatch.setattr(reproduce, "experiment_1", lambda *a, **k: calls.append("experiment_1"))
    bad = Path(shutil.copytree(SHIPPED, tmp_path / "cut"))
    text = (bad / "equilibrium.csv").read_text().rstrip("\n")
    (bad / "equilibrium.csv").write_text(text[:text.rindex(",") + 5] + "\n")
    for argv in (["diagnose", str(bad), "--out", str(tmp_path / "d")],
                 ["reproduce", "--data", str(bad), "--out", str(tmp_path / "r")]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert "equilibrium.csv: row 18 (line 19), column 'y_m'" in err, err
        assert not (tmp_path / "d").exists() and not (tmp_path / "r").exists()
    assert calls == []


def test_virtual_rig_shows_progress_on_stderr(tmp_path, capsys):
    argv = ["virtual-rig", "--out", str(tmp_path / "f"), "--speeds", "3,100", "--mesh", "16x3", "--orbit-mesh", "16x3",
            "--orbit-revolutions", "1", "--samples-per-revolution", "16"]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert "virtual-rig: equilibria and coefficients" in captured.err and "| 2/2 " in captured.err
    assert "virtual-rig: orbit at 21 rev/s" in captured.err and "4/4 rev" in captured.err
    assert "virtual-rig" not in captured.out  # progress goes to stderr, results to stdout
    assert (tmp_path / "f" / "orbit.csv").exists()
