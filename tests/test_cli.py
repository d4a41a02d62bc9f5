"""The command line: outputs, exit codes and one-line errors with no partial files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from afpsim.config import Config, config_to_toml, load_config
from afpsim.contracts import JOINT_NAMES
from afpsim.machine import default_machine_path


def afpsim(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "afpsim", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_config_prints_the_default_as_loadable_toml(tmp_path: Path) -> None:
    res = afpsim("config")
    assert res.returncode == 0, res.stderr
    (tmp_path / "c.toml").write_text(res.stdout)
    assert load_config(tmp_path / "c.toml") == Config()


def test_scene_writes_a_standalone_scene(tmp_path: Path) -> None:
    import mujoco

    res = afpsim("scene", "--out", str(tmp_path / "o"), "--quiet")
    assert res.returncode == 0, res.stderr
    assert res.stdout == ""
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["mandrel.stl", "scene.xml"]
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "o" / "scene.xml"))
    assert tuple(model.joint(i).name for i in range(7)) == JOINT_NAMES


def _reversed_range_machine(tmp_path: Path) -> Path:
    text = default_machine_path().read_text().replace("range_m = [-1.1, 1.1]", "range_m = [1.1, -1.1]")
    assert "[1.1, -1.1]" in text
    path = tmp_path / "machine.toml"
    path.write_text(text)
    return path


BAD_INPUTS = {
    "zero scale": ("[mandrel]\nscale = 0.0\n", "mandrel.scale"),
    "negative scale": ("[mandrel]\nscale = -2.0\n", "mandrel.scale"),
    "negative length": ("[mandrel]\nbase_length_m = -0.4\n", "mandrel.base_length_m"),
    "zero diameter": ("[mandrel]\nbase_throat_diameter_m = 0\n", "mandrel.base_throat_diameter_m"),
    "radius above bend radius": ("[mandrel]\noffset_ratio = 2.0\n", "offset_ratio"),
    "unknown key": ("[mandrel]\nscael = 3.0\n", "mandrel.scael"),
    "unknown section": ("[mandrell]\nscale = 3.0\n", "mandrell"),
    "too few sections": ("[mandrel]\nn_sections = 5\nn_around = 16\n", "mandrel.n_sections"),
    "not toml": ("[mandrel\n", "not valid TOML"),
}


@pytest.mark.parametrize("command", ["scene", "run"])
@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_exits_2_with_one_line_and_no_files(tmp_path: Path, case: str, command: str) -> None:
    text, key = BAD_INPUTS[case]
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    res = afpsim(command, "--config", str(cfg), "--out", str(out))
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0], res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists() or list(out.iterdir()) == []


def test_reversed_joint_range_in_machine_file_exits_2(tmp_path: Path) -> None:
    machine = _reversed_range_machine(tmp_path)
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[machine]\nfile = "{machine}"\n')
    out = tmp_path / "out"
    res = afpsim("scene", "--config", str(cfg), "--out", str(out))
    assert res.returncode == 2
    line = res.stderr.strip()
    assert "\n" not in line and "range_m" in line and "wrong order" in line and "lower < upper" in line
    assert not out.exists() or list(out.iterdir()) == []


def test_bad_arguments_exit_2_with_one_line() -> None:
    res = afpsim("scene", "--bogus")
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1


def test_default_config_text_is_what_afpsim_config_prints() -> None:
    assert afpsim("config").stdout == config_to_toml(Config())


SHORT = "[course]\nalpha_deg = 45.0\ns0_m = 0.6\nphi0_deg = -30.0\ntrim_end_m = 0.6216\n"


@pytest.mark.parametrize(
    ("args", "see"),
    [(["--bogus"], "(see afpsim --help)"), (["manifold", "--pose", "x"], "(see afpsim manifold --help)")],
)
def test_a_parser_error_names_the_program_once(args: list[str], see: str) -> None:
    res = afpsim(*args)
    assert res.returncode == 2
    line = res.stderr.strip()
    assert "\n" not in line and line.endswith(see) and "afpsim afpsim" not in line, res.stderr


def test_no_command_exits_2_with_one_line_on_stderr() -> None:
    res = afpsim()
    assert res.returncode == 2
    line = res.stderr.strip()
    assert "\n" not in line and line.startswith("afpsim: error: a command is required; allowed: config, scene,")


def test_workers_out_of_range_are_refused_naming_the_key_and_the_range(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from afpsim.app.cli import main
    from afpsim.app.executors import max_workers

    for value in ("-1", str(max_workers() + 1)):
        assert main(["part", "--workers", value, "--no-sim", "--out", str(tmp_path / "o")]) == 2
        line = capsys.readouterr().err.strip()
        assert "\n" not in line and f"--workers = {value} is out of range" in line, line
        assert f"allowed: 0 (one per CPU) or 1..{max_workers()} (this machine's memory at 320 MiB a worker)" in line
        assert not (tmp_path / "o").exists()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_failing_stdout_after_the_publish_is_a_warning_not_a_failure(tmp_path: Path) -> None:
    (tmp_path / "c.toml").write_text(SHORT)
    with open("/dev/full", "w") as full:
        res = subprocess.run(
            [sys.executable, "-m", "afpsim", "path", "--config", str(tmp_path / "c.toml"), "--out",
             str(tmp_path / "o")],
            stdout=full, stderr=subprocess.PIPE, text=True, timeout=300,
        )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip() == (
        "afpsim: warning: stdout: No space left on device; the summary was not printed "
        "(--out holds the finished output)"
    )
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["course.png", "desired_path.csv"]
    with open("/dev/full", "w") as full:
        res = subprocess.run(
            [sys.executable, "-m", "afpsim", "config"], stdout=full, stderr=subprocess.PIPE, text=True, timeout=300
        )
    assert res.returncode == 2  # the configuration is the output of `afpsim config`
    assert res.stderr.strip() == "afpsim: error: stdout: cannot write the configuration (No space left on device)"


def test_a_closed_stdout_pipe_after_the_publish_is_a_warning_not_a_failure(tmp_path: Path) -> None:
    (tmp_path / "c.toml").write_text(SHORT)
    proc = subprocess.Popen(
        [sys.executable, "-m", "afpsim", "path", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader went away (`| head -0`)
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == 0, err
    assert (
        err.strip()
        == "afpsim: warning: stdout: Broken pipe; the summary was not printed (--out holds the finished output)"
    )
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["course.png", "desired_path.csv"]
