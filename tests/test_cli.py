"""The ``sgnav`` command line: help, heavy imports, ``check``, and one-line errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sgnav.cli.main import COMMANDS

REPO_ROOT = Path(__file__).resolve().parent.parent
# Imports that would make `sgnav --help` slow; subcommand modules import them inside func.
HEAVY_MODULES = ("cv2", "gtsam", "open3d", "rerun", "sklearn", "scipy", "matplotlib", "tqdm")


def test_help_lists_every_subcommand_without_heavy_imports():
    probe = (
        "import sys, io, contextlib\n"
        "from sgnav.cli.main import main\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit as e:\n"
        "        code = e.code\n"
        f"heavy = [m for m in {HEAVY_MODULES!r} if m in sys.modules]\n"
        "print(repr((code, heavy, buf.getvalue())))\n"
    )
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=20, cwd=REPO_ROOT, check=True)
    code, heavy, text = eval(proc.stdout)  # noqa: S307 - our own repr
    assert code == 0
    assert heavy == [], f"--help imported {heavy}"
    for name in COMMANDS:
        assert f"    {name} " in text or f"    {name}\n" in text, text


def test_console_entry_point_help(run_cli_subprocess):
    result = run_cli_subprocess("--help")
    assert result.code == 0
    assert "check" in result.out and result.err == ""
    version = run_cli_subprocess("--version")
    assert version.code == 0 and version.out.startswith("sgnav ")


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_has_help(run_cli, command):
    result = run_cli(command, "--help")
    assert result.code == 0
    assert result.out.startswith(f"usage: sgnav {command}")
    assert "--quiet" in result.out


def test_only_implemented_commands_are_offered(run_cli):
    # argparse names every choice it accepts when it refuses one
    result = run_cli("no-such-command")
    assert result.code == 2
    offered = re.search(r"choose from (.*)\)", result.err).group(1)
    assert sorted(re.findall(r"[\w-]+", offered)) == sorted(COMMANDS)
    for name in COMMANDS:
        assert (REPO_ROOT / "sgnav" / "cli" / f"{name}_cmd.py").is_file()


def test_check_prints_summary(tmp_path, make_run_log, run_cli):
    written = make_run_log(tmp_path / "run", frames=4, masks=True)
    result = run_cli("check", written.run_dir)
    assert result.code == 0, result.err
    assert result.err == ""
    lines = result.out.splitlines()
    assert lines[0].startswith(f"run        {written.run_dir} (source sim, camera 64x48)")
    assert "frames     4" in lines
    assert "duration   7.500 s" in lines
    assert "truth      yes" in lines
    assert "kinds      command 4, frame 4, init_motion 1, odometry 4, truth 4" in lines
    as_json = run_cli("check", "--json", written.run_dir)
    summary = json.loads(as_json.out)
    assert summary["frames"] == 4 and summary["duration_s"] == 7.5


def test_check_without_truth(tmp_path, make_run_log, run_cli):
    written = make_run_log(tmp_path / "run", frames=2, truth=False)
    result = run_cli("check", written.run_dir)
    assert result.code == 0 and "truth      no" in result.out


def _break_events(run_dir: Path, line_no: int, text: str) -> None:
    path = run_dir / "events.jsonl"
    lines = path.read_text().splitlines()
    lines.insert(line_no - 1, text)
    path.write_text("\n".join(lines) + "\n")


def _break_image(run_dir: Path) -> None:
    (run_dir / "frames" / "000002.png").write_bytes(b"garbage")


def _break_mask(run_dir: Path) -> None:
    (run_dir / "masks" / "000001.png").write_bytes(b"garbage")


def _break_truth(run_dir: Path) -> None:
    path = run_dir / "truth.tum"
    lines = path.read_text().splitlines()
    lines[1] = "2.5 0 0 zero 0 0 0 1"
    path.write_text("\n".join(lines) + "\n")


def _break_meta(run_dir: Path) -> None:
    meta = json.loads((run_dir / "meta.json").read_text())
    meta["version"] = 7
    (run_dir / "meta.json").write_text(json.dumps(meta))


@pytest.mark.parametrize(
    ("breaker", "where", "message"),
    [
        (lambda d: _break_events(d, 3, "{oops"), "events.jsonl:3: ", "not valid JSON"),
        (lambda d: _break_events(d, 6, '{"kind": "frame"}'), "events.jsonl:6: ", "no 't'"),
        (lambda d: _break_events(d, 6, '{"t": 1.0, "kind": "odometry"}'), "events.jsonl:6: ",
         "time goes backwards"),
        (lambda d: _break_events(d, 2, '{"t": 0.0, "kind": "frame", "image": "../x.png"}'),
         "events.jsonl:2: ", "leaves the run directory"),
        (lambda d: _break_events(d, 2, '{"t": 0.0, "kind": "frame", "image": "/x.png"}'),
         "events.jsonl:2: ", "is absolute"),
        (lambda d: (d / "frames" / "000001.png").unlink(), "frames/000001.png: ",
         "image is missing"),
        (_break_image, "frames/000002.png: ", "cannot be decoded"),
        (_break_mask, "masks/000001.png: ", "cannot be decoded"),
        (_break_truth, "truth.tum:2: ", "not a number"),
        (_break_meta, "meta.json: ", "newer than this sgnav reads"),
        (lambda d: (d / "meta.json").unlink(), "run: ", "missing meta.json"),
    ],
)
def test_check_bad_input_is_one_error_line(tmp_path, make_run_log, run_cli, breaker, where,
                                           message):
    written = make_run_log(tmp_path / "run", frames=4, masks=True)
    breaker(written.run_dir)
    result = run_cli("check", written.run_dir)
    assert result.code == 2
    assert result.out == ""
    err_lines = result.err.splitlines()
    assert len(err_lines) == 1, result.err
    assert err_lines[0].startswith("sgnav: error: ")
    assert where in err_lines[0] and message in err_lines[0], err_lines[0]
    assert str(tmp_path) in err_lines[0]


def test_check_bad_input_in_a_subprocess_has_no_traceback(tmp_path, make_run_log,
                                                          run_cli_subprocess):
    written = make_run_log(tmp_path / "run", frames=2)
    _break_events(written.run_dir, 4, "not json at all")
    result = run_cli_subprocess("check", written.run_dir)
    assert result.code == 2
    assert result.err == f"sgnav: error: {written.events_path}:4: not valid JSON " \
                         f"(Expecting value)\n"
    missing = run_cli_subprocess("check", tmp_path / "absent")
    assert missing.code == 2
    assert missing.err == f"sgnav: error: {tmp_path / 'absent'}: not a run directory\n"


def test_usage_errors_exit_2_with_one_error_line(run_cli):
    for argv in ([], ["frobnicate"], ["check"], ["check", "a", "b"]):
        result = run_cli(*argv)
        assert result.code == 2, argv
        errors = [ln for ln in result.err.splitlines() if ln.startswith("sgnav: error:")]
        assert len(errors) == 1, (argv, result.err)
        assert "Traceback" not in result.err


def test_os_errors_become_one_line(tmp_path, make_run_log, run_cli, monkeypatch):
    written = make_run_log(tmp_path / "run", frames=1)

    def denied(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(written.events_path))

    monkeypatch.setattr("sgnav.io.runlog.open", denied, raising=False)
    result = run_cli("check", written.run_dir)
    assert result.code == 2
    assert result.err == f"sgnav: error: {written.events_path}: Permission denied\n"


def test_check_accepts_a_cut_last_record_and_says_so(tmp_path, make_run_log, run_cli):
    written = make_run_log(tmp_path / "run", frames=3)
    text = written.events_path.read_text()
    written.events_path.write_text(text + '{"t": 9.0, "kind": "comm')
    truth = written.run_dir / "truth.tum"
    truth.write_text(truth.read_text() + "9.0 0.1 0.2")
    result = run_cli("check", written.run_dir)
    assert result.code == 0, result.err
    assert "frames     3" in result.out
    assert "note       the last record was cut off" in result.out


def test_batch_says_where_the_scale_came_from():
    from sgnav.cli.batch_cmd import scale_verdict

    assert scale_verdict({"init": "two_view"}).startswith("scale: arbitrary")
    sim = {"init": "known_motion", "odometry_used": True, "odometry_speed_scale": 0.98,
           "floor_prior": True, "scale_sources": {"disagreement": None}}
    assert scale_verdict(sim) == ("scale from the known initial motion, the odometry "
                                  "(speed scale estimated), the floor")
    road = {"init": "two_view", "odometry_used": True, "odometry_speed_scale": None,
            "floor_prior": True, "scale_sources": {"disagreement": "floor 0.5, odometry 1"}}
    assert scale_verdict(road).endswith("doubtful: floor 0.5, odometry 1")
    off = {**road, "floor_prior": False,
           "floor_switched_off": {"reason": "floor 0.5, odometry 1"}}
    assert scale_verdict(off) == ("scale from the odometry; the floor was switched off: "
                                  "floor 0.5, odometry 1")
    restarted = scale_verdict({"init": "two_view", "map_restarts": 2})
    assert restarted.startswith("scale: arbitrary") and "started over 2 time(s)" in restarted
