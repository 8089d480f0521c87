"""Throwaway TLS material for the deployment tests: an authority and the certificates it signs.

Needs the ``cryptography`` package (a test calls ``pytest.importorskip("cryptography")``
first). Keys are EC P-256, written as PEM with the private keys in mode 0600, valid
for a day.
"""

from __future__ import annotations

import datetime
import ipaddress
from pathlib import Path
from typing import NamedTuple


class Pem(NamedTuple):
    """A key pair in memory (to sign with) and its files on disk."""

    key: object
    cert: object
    key_path: str
    cert_path: str


def make_pem(folder: Path, name: str, issuer: Pem | None = None, hosts=("127.0.0.1",)) -> Pem:
    """A key and a certificate for ``name``: a self-signed authority when ``issuer`` is
    ``None``, else a leaf signed by ``issuer`` naming ``localhost`` and ``hosts`` (IP
    addresses) as its subject alternative names."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = datetime.datetime.now(datetime.UTC)
    builder = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(issuer.cert.subject if issuer else subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(hours=1))
        .not_valid_after(now + datetime.timedelta(days=1))
    )
    if issuer is None:
        builder = builder.add_extension(x509.BasicConstraints(ca=True, path_length=None), True)
    else:
        names = [x509.DNSName("localhost")]
        names += [x509.IPAddress(ipaddress.ip_address(h)) for h in hosts]
        builder = builder.add_extension(x509.SubjectAlternativeName(names), False)
    cert = builder.sign(issuer.key if issuer else key, hashes.SHA256())
    folder = Path(folder)
    key_path, cert_path = folder / f"{name}.key", folder / f"{name}.pem"
    key_path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    key_path.chmod(0o600)
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return Pem(key, cert, str(key_path), str(cert_path))


def tls_files(folder: Path, ca: Pem, name: str, hosts=("127.0.0.1",)):
    """The :class:`~toolkit.deploy.session.TlsFiles` of a fresh leaf ``name`` signed by ``ca``."""
    from toolkit.deploy.session import TlsFiles

    leaf = make_pem(folder, name, ca, hosts)
    return TlsFiles(root_ca=ca.cert_path, certificate=leaf.cert_path, private_key=leaf.key_path)
