"""A throw-away PKI for the zenoh TLS tests, made with the ``cryptography`` package: a CA, a server certificate for
localhost / 127.0.0.1 and client certificates whose common name is the client's name (mTLS + access control)."""

from __future__ import annotations

import datetime
import ipaddress
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID


@dataclass(frozen=True)
class Pki:
    dir: Path
    ca: Path  # CA certificate (PEM)
    server_cert: Path
    server_key: Path

    def client(self, name: str) -> tuple[Path, Path]:
        """(certificate, key) of client ``name`` (common name = ``name``)."""
        return self.dir / f"{name}.pem", self.dir / f"{name}.key"


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _write(path: Path, key: ec.EllipticCurvePrivateKey, cert: x509.Certificate) -> None:
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    path.with_suffix(".key").write_bytes(pem)
    path.with_suffix(".pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _builder(subject: str, issuer: x509.Name, key: ec.EllipticCurvePrivateKey) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.UTC)
    return (x509.CertificateBuilder().subject_name(_name(subject)).issuer_name(issuer).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=1)))  # fmt: skip


def make_pki(directory: Path, clients: tuple[str, ...] = ()) -> Pki:
    """Write ca.pem/.key, server.pem/.key (localhost, 127.0.0.1) and NAME.pem/.key per client into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_usage = x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                             key_encipherment=False, data_encipherment=False, key_agreement=False,
                             encipher_only=False, decipher_only=False)  # fmt: skip
    ca = (_builder("flycam test CA", _name("flycam test CA"), ca_key)
          .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
          .add_extension(ca_usage, critical=True).sign(ca_key, hashes.SHA256()))  # fmt: skip
    _write(directory / "ca", ca_key, ca)
    leaves = [("server", "localhost", [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))],
               ExtendedKeyUsageOID.SERVER_AUTH)]  # fmt: skip
    leaves += [(c, c, [x509.DNSName(c)], ExtendedKeyUsageOID.CLIENT_AUTH) for c in clients]
    for file, cn, san, usage in leaves:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (_builder(cn, ca.subject, key)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.SubjectAlternativeName(san), critical=False)
                .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
                .sign(ca_key, hashes.SHA256()))  # fmt: skip
        _write(directory / file, key, cert)
    return Pki(directory, directory / "ca.pem", directory / "server.pem", directory / "server.key")
