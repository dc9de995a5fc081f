"""Command line: bad arguments and unreadable files give one line and exit code 2."""

import subprocess
import sys

import pytest

from app.__main__ import build_parser, prepare


@pytest.mark.parametrize("argv, message", [
    (["--components", "0"], "--components must be between 1 and 50"),
    (["--data", "/nonexistent/poses.csv"], "no such file"),
    (["--link", "hand"], "--link needs --urdf"),
    (["--data", "a.csv", "--urdf", "b.urdf"], "not both"),
    (["--urdf", "/nonexistent/robot.urdf"], "no such file"),
    (["--model", "/nonexistent/m.json"], "cannot read model file"),
])
def test_bad_arguments_exit_2_with_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        prepare(build_parser().parse_args(argv))
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_bad_model_file_and_unknown_option(tmp_path, capsys):
    bad = tmp_path / "m.json"
    bad.write_text('{"format": "something else"}', encoding="utf-8")
    with pytest.raises(SystemExit) as info:
        prepare(build_parser().parse_args(["--model", str(bad)]))
    assert info.value.code == 2 and "not a qgmm model file" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(["--colour", "red"])
    assert info.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_python_m_app_reports_without_traceback(tmp_path):
    bad = tmp_path / "broken.csv"
    bad.write_text("x,y\n1\n", encoding="utf-8")
    out = subprocess.run([sys.executable, "-m", "app", "--data", str(bad)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.startswith("qgmm-app: error:") and out.stderr.count("\n") == 1
