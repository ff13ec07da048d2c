"""Certificates for a closed swarm: one CA, one certificate per process (mutual TLS).

``swarmrt certs OUT --robots R0,R1,…`` writes, with the ``cryptography`` package::

    OUT/ca.pem               the run's certificate authority (give it to every process)
    OUT/ca.key               the CA's private key (0600; keep it off the robots)
    OUT/<name>.pem           a process's certificate, common name = <name>
    OUT/<name>.key           its private key (0600, PKCS#8)

for ``<name>`` in ``router``, ``plant``, ``supervisor``, ``monitor``, ``ros2`` (the ROS 2
mirror) and every robot id. Every leaf certificate is good for both sides of a TLS handshake
(server and client auth), so any process may listen or connect. Zenoh checks the name of the host
it connects to against the certificate of the process that listens (``verify_name_on_connect``):
the router's certificate names ``localhost``, ``127.0.0.1`` and every ``--host`` given (the DNS
names or IP addresses robots use to reach it, e.g. ``--host router`` under docker compose,
``--host 10.77.0.1``).

The common name is what Zenoh's access control matches (``subjects: [{cert_common_names: …}]``,
see :mod:`swarmrt.runtime.acl`), so a process can act only as the process its certificate names.
Keys are ECDSA P-256; certificates are valid for ``days`` (default 365).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

SERVICE_NAMES = ("router", "plant", "supervisor", "monitor", "ros2")
CA_CERT = "ca.pem"
CA_KEY = "ca.key"


def cert_path(out: Path, name: str) -> Path:
    """Certificate of process ``name`` in a directory written by :func:`write_certs`."""
    return Path(out) / f"{name}.pem"


def key_path(out: Path, name: str) -> Path:
    """Private key of process ``name`` in a directory written by :func:`write_certs`."""
    return Path(out) / f"{name}.key"


@dataclass(frozen=True)
class CertSet:
    """What :func:`write_certs` wrote."""

    out: Path
    ca: Path
    names: tuple[str, ...]


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "swarmrt"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _san(hosts: Iterable[str]) -> x509.SubjectAlternativeName:
    entries: list[x509.GeneralName] = []
    for h in dict.fromkeys(hosts):
        try:
            entries.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            entries.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(entries)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def check_names(names: Sequence[str]) -> list[str]:
    """Process names usable as file names and common names; raises ValueError otherwise."""
    out = []
    for n in names:
        n = n.strip()
        if not n or not all(c.isalnum() or c in "_-" for c in n):
            raise ValueError(f"process name {n!r}: use letters, digits, '_' or '-'")
        out.append(n)
    if len(set(out)) != len(out):
        raise ValueError(f"process names repeat: {', '.join(out)}")
    return out


def write_certs(
    out: Path,
    robots: Sequence[str],
    hosts: Sequence[str] = (),
    days: int = 365,
) -> CertSet:
    """Write a CA and one certificate per process (services and ``robots``) into ``out``.

    hosts: extra DNS names / IP addresses the router is reached by (its certificate's SAN).
    Every certificate's SAN holds ``localhost``, ``127.0.0.1``, its own name and ``hosts``, so
    any process may also be the listening side.
    """
    names = check_names([*SERVICE_NAMES, *robots])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    now = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=5)
    until = now + dt.timedelta(days=days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name("swarmrt CA")
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name).issuer_name(ca_name)
        .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
        .not_valid_before(now).not_valid_after(until)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                     content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False,
                                     encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()),
                       critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    _write_cert(out / CA_CERT, ca)
    _write_key(out / CA_KEY, ca_key)
    ski = ca.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    for name in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(_name(name)).issuer_name(ca_name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now).not_valid_after(until)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False,
                                         crl_sign=False, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=True, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
            .add_extension(_san(["localhost", "127.0.0.1", name, *hosts]), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ski),
                           critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        _write_cert(cert_path(out, name), cert)
        _write_key(key_path(out, name), key)
    return CertSet(out=out, ca=out / CA_CERT, names=tuple(names))


def common_name(cert_file: Path) -> str:
    """The common name of a PEM certificate (what access control matches)."""
    cert = x509.load_pem_x509_certificate(Path(cert_file).read_bytes())
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""
