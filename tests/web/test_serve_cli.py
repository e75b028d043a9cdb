"""``probescan serve``'s refusals: one error line, exit 1, nothing served."""

from __future__ import annotations

import socket

from probescan.cli.main import main


def _argv(tmp_path, probe_files, *extra):
    rig_json, probe_json = probe_files
    return ["serve", "--session", str(tmp_path / "s"), "--rig", str(rig_json),
            "--probe", str(probe_json), "--cameras", "sim", "--trigger", "sim",
            "--port", "0", *extra]  # fmt: skip


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("probescan: error: "), err
    return err[0]


def test_a_missing_calibration_file_is_one_line(tmp_path, probe_files, capsys):
    argv = _argv(tmp_path, probe_files)
    argv[argv.index("--rig") + 1] = str(tmp_path / "nope.json")
    assert main(argv) == 1
    assert "nope.json" in _one_error_line(capsys)
    assert not (tmp_path / "s").exists()  # no session started


def test_a_port_in_use_is_one_line(tmp_path, probe_files, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        argv = _argv(tmp_path, probe_files)
        argv[argv.index("--port") + 1] = str(port)
        assert main(argv) == 1
    assert f"cannot listen on 127.0.0.1:{port}" in _one_error_line(capsys)


def test_bad_specs_and_addresses(tmp_path, probe_files, capsys):
    argv = _argv(tmp_path, probe_files)
    argv[argv.index("--cameras") + 1] = "usb:3"
    assert main(argv) == 1
    assert "--cameras" in _one_error_line(capsys)
    assert main(_argv(tmp_path, probe_files, "--host", "no such host.invalid")) == 1
    assert "--host" in _one_error_line(capsys)
    assert main(_argv(tmp_path, probe_files, "--port", "70000")) == 2
    capsys.readouterr()
    assert main(_argv(tmp_path, probe_files, "--max-tip-std-mm", "-1")) == 2
    capsys.readouterr()
    assert main(_argv(tmp_path, probe_files, "--projector", "beamer")) == 1
    assert "--projector" in _one_error_line(capsys)
    # the virtual cameras see no real projector
    assert main(_argv(tmp_path, probe_files, "--projector", "sdl:0")) == 1
    assert "--projector" in _one_error_line(capsys)
