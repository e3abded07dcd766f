"""``--zenoh-config FILE`` on both ends of the live link, with real processes on loopback:
a config file's own endpoint is used, and Zenoh's TLS transport works with certificates
given only in the config files (made here with openssl)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from backend.core.errors import GaitwiseError
from backend.sources.robot import RobotSource
from backend.sources.zenoh_link import open_session

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_robot_link import ROOT, _free_port, _take, _wait  # noqa: E402


def _robot_sim(*args: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "backend.cli", "robot-sim", "--json", *args], cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if not line:
        proc.wait(timeout=30)
        pytest.fail(f"robot-sim did not start: {proc.stderr.read() if proc.stderr else ''}")
    return proc


@pytest.fixture
def procs() -> Iterator[list[subprocess.Popen[str]]]:
    made: list[subprocess.Popen[str]] = []
    yield made
    for p in made:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def test_the_config_file_s_own_listen_endpoint_is_used(
        tmp_path: Path, procs: list[subprocess.Popen[str]]) -> None:
    port = _free_port()
    conf = tmp_path / "robot.json5"
    conf.write_text(json.dumps({"listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                                "scouting": {"multicast": {"enabled": False}}}))
    procs.append(_robot_sim("--zenoh-config", str(conf)))  # no --listen: the file's
    with RobotSource(connect=[f"tcp/127.0.0.1:{port}"]) as src:
        _wait(lambda: src.link_up, "the link on the file's endpoint")
        assert len(_take(src, 5)) == 5
        src.command_gait("B")
        _wait(lambda: src.link_info().command.acknowledged, "the ack over the file's endpoint")


def _certificates(folder: Path) -> tuple[Path, Path, Path]:
    """A CA and a server certificate for localhost / 127.0.0.1 (P-256: made in a blink)."""
    openssl = shutil.which("openssl")
    if openssl is None:
        pytest.skip("openssl is not installed: no certificates for the TLS test")
    ca, ca_key = folder / "ca.pem", folder / "ca.key"
    cert, key, csr = folder / "server.pem", folder / "server.key", folder / "server.csr"
    ext = folder / "ext.cnf"
    ext.write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                   "extendedKeyUsage=serverAuth\n")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    for cmd in ([openssl, "req", "-x509", *ec, "-keyout", ca_key, "-out", ca, "-days", "2",
                 "-subj", "/CN=gaitwise test CA"],
                [openssl, "req", *ec, "-keyout", key, "-out", csr, "-subj", "/CN=localhost"],
                [openssl, "x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key,
                 "-CAcreateserial", "-out", cert, "-days", "2", "-extfile", ext]):
        subprocess.run([str(c) for c in cmd], check=True, capture_output=True, timeout=60)
    return ca, cert, key


def test_tls_with_certificates_from_the_config_files(
        tmp_path: Path, procs: list[subprocess.Popen[str]]) -> None:
    ca, cert, key = _certificates(tmp_path)
    port = _free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    # Without the certificates a TLS listener cannot even open: the config file is what
    # carries them through to Zenoh.
    with pytest.raises(GaitwiseError, match="TLS"):
        open_session(listen=[endpoint])
    robot_conf, console_conf = tmp_path / "robot.json5", tmp_path / "console.json5"
    robot_conf.write_text(json.dumps({"transport": {"link": {"tls": {
        "listen_certificate": str(cert), "listen_private_key": str(key)}}}}))
    console_conf.write_text(json.dumps({"transport": {"link": {"tls": {
        "root_ca_certificate": str(ca)}}}}))
    procs.append(_robot_sim("--listen", endpoint, "--zenoh-config", str(robot_conf)))
    # The name checked against the certificate: localhost (the certificate names both).
    with RobotSource(connect=[f"tls/localhost:{port}"], zenoh_config=console_conf) as src:
        _wait(lambda: src.link_up, "the link over TLS")
        assert len(_take(src, 5)) == 5
        src.command_gait("C")
        _wait(lambda: src.link_info().command.acknowledged, "the ack over TLS")
        _wait(lambda: (r := src.link_info().robot) is not None and r.gait == "C",
              "the robot walking C")
