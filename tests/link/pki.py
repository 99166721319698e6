"""Test certificates made with the ``openssl`` CLI (``cryptography`` is not installed).

EC P-256 keys (PKCS#8), a CA, and leaf certificates whose common name is the identity access
control matches; every leaf carries SAN ``DNS:localhost, IP:127.0.0.1`` and both server and
client key usages, so one certificate serves for listening and for connecting.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

EXT = ("subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n"
       "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\n")


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def _key_args(key: str) -> list[str]:
    return ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes", "-keyout", key]


def make_ca(d: Path, name: str) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("no openssl CLI to make test certificates")
    _openssl("req", "-x509", *_key_args(f"{name}.key"), "-out", f"{name}.pem", "-days", "2",
             "-subj", f"/CN={name}", cwd=d)
    return d / f"{name}.pem"


def make_leaf(d: Path, ca: str, cn: str) -> tuple[Path, Path]:
    (d / "ext.cnf").write_text(EXT)
    _openssl("req", *_key_args(f"{cn}.key"), "-out", f"{cn}.csr", "-subj", f"/CN={cn}", cwd=d)
    _openssl("x509", "-req", "-in", f"{cn}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
             "-CAcreateserial", "-out", f"{cn}.pem", "-days", "2", "-extfile", "ext.cnf", cwd=d)
    return d / f"{cn}.pem", d / f"{cn}.key"
