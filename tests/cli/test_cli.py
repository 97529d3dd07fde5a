"""The ``pneutele`` command: usage errors name the flag, --help shows defaults, outputs go where --out says."""

import os
from pathlib import Path

import pytest

from pneutele_gym.cli import main, resolve_out


def usage_error(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("argv,flag", [
    (["map", "--t-final", "-1"], "--t-final"),
    (["map", "--t-final", "nan"], "--t-final"),
    (["map", "--workers", "0"], "--workers"),
    (["map", "--x", "K_rb", "a,b"], "--x"),
    (["map", "--y", "stiffness", ""], "--y"),
    (["map", "--x", "mass", "1,2"], "--x"),
    (["map", "--scenario", "lunar"], "--scenario"),
    (["map", "--out", "map.txt"], "--out"),
    (["demo", "--seconds", "-1"], "--seconds"),
    (["demo", "--seconds", "1e308"], "--seconds"),
    (["demo", "--seed", "-1"], "--seed"),
    (["demo", "--seed", "1.5"], "--seed"),
    (["demo", "--scenario", "lunar"], "--scenario"),
    (["demo", "--out", ""], "--out"),
])
def test_bad_values_are_usage_errors_naming_the_flag(argv, flag, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    err = usage_error(argv, capsys)
    assert f"argument {flag}" in err, err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing written, nothing computed


def test_a_bad_grid_value_is_a_usage_error_naming_the_axis(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    err = usage_error(["map", "--x", "K_rb", "-5", "--y", "stiffness", "1200", "--t-final", "0.05",
                       "--backend", "serial"], capsys)
    assert "argument --x/--y" in err and "K_rb" in err, err


@pytest.mark.parametrize("cmd,defaults", [
    ("demo", ["(default: soft-spring)", "(default: 10.0)", "(default: runs/demo-episode.png)"]),
    ("map", ["(default: 4.0)", "(default: processes)", "(default: runs/stability-map.png)"]),
])
def test_help_shows_the_defaults(cmd, defaults, capsys):
    with pytest.raises(SystemExit):
        main([cmd, "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for d in defaults:
        assert d in out


def test_out_paths_resolve_as_documented(tmp_path):
    assert resolve_out(str(tmp_path / "a.pdf"), "x.png") == tmp_path / "a.pdf"
    assert resolve_out(str(tmp_path / "name"), "x.png") == tmp_path / "name.png"
    assert resolve_out(str(tmp_path), "x.png") == tmp_path / "x.png"
    assert resolve_out(str(tmp_path / "new") + "/", "x.png") == tmp_path / "new" / "x.png"
    assert resolve_out(str(tmp_path / "results.v2" / "map"), "x.png") == tmp_path / "results.v2" / "map.png"
    with pytest.raises(ValueError, match="must name a file"):
        resolve_out("", "x.png")


@pytest.mark.parametrize("out,expected", [("plots/ep", "plots/ep.png"), ("plots/", "plots/demo-episode.png"),
                                          ("ep.svg", "ep.svg")])
def test_demo_writes_what_it_reports(out, expected, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--seconds", "0.02", "--out", out]) == 0
    printed = capsys.readouterr().out
    assert f"plot written to {expected}" in printed
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file()) == [expected]


def test_demo_into_an_existing_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "figs").mkdir()
    assert main(["demo", "--seconds", "0.02", "--out", "figs"]) == 0
    assert (tmp_path / "figs" / "demo-episode.png").is_file()


def test_map_writes_inside_the_directory_it_names_and_nothing_in_the_cwd(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results.csv").write_text("unrelated\n")
    argv = ["map", "--x", "K_rb", "3000", "--y", "stiffness", "1200", "--t-final", "0.05", "--backend", "serial"]
    assert main([*argv, "--out", "results.v2/map"]) == 0
    assert (tmp_path / "results.csv").read_text() == "unrelated\n"
    assert sorted(p.name for p in (tmp_path / "results.v2").iterdir()) == ["map.csv", "map.json", "map.png"]
    assert "results.v2/map.png and results.v2/map.csv (results.v2/map.json)" in capsys.readouterr().out
    assert main(argv) == 0  # the default goes under runs/, never into the working directory itself
    files = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert files == ["results.csv", "results.v2/map.csv", "results.v2/map.json", "results.v2/map.png",
                     "runs/stability-map.csv", "runs/stability-map.json", "runs/stability-map.png"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_an_unwritable_output_directory_fails_before_computing(tmp_path, monkeypatch, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        err = usage_error(["demo", "--out", str(locked / "x.png")], capsys)
    finally:
        locked.chmod(0o700)
    assert "argument --out: cannot write into" in err
    assert not Path(locked / "x.png").exists()
