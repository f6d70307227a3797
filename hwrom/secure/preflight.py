"""Why a secured connection would fail, named before Zenoh opens it (Zenoh only says "Unable to connect").

:func:`check_identity` checks a member's own files: present, its certificate issued by the society's
CA, valid now, its CN its id, its key its certificate's, not revoked in the signed roster.
:func:`probe` runs one TLS handshake with the member's certificate against a router (after Zenoh
refused, never before: a failed handshake stalls a Zenoh listener's accepts about 100 ms) and
returns what the TLS library says went wrong.
"""

from __future__ import annotations

import datetime as dt
import socket
import ssl

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import NameOID

from hwrom_net.secure import Identity

from .keystore import Keystore, KeystoreError


def check_identity(ident: Identity, store: Keystore | None = None) -> None:
    """Raise :class:`KeystoreError` naming the first thing that would make the router refuse ``ident``.

    Checks, in order: the files exist; the certificate is the CA's; it is valid now; its CN is the
    member's id; the private key is the certificate's; the id is not revoked (when ``store`` is given).
    """
    missing = ident.missing()
    if missing:
        what = "revoked (its private key was deleted)" if store and store.roster().is_revoked(ident.member) else \
            "not in this keystore (hwrom keys add " + ident.member + ")"
        raise KeystoreError(f"{ident.member}: {missing[0]} is missing: {what}")
    try:
        cert = x509.load_pem_x509_certificate(ident.cert.read_bytes())
        ca = x509.load_pem_x509_certificate(ident.ca.read_bytes())
        key = serialization.load_pem_private_key(ident.key.read_bytes(), None)
    except ValueError as exc:
        raise KeystoreError(f"{ident.member}: unreadable PEM in {ident.keys_dir}: {exc}") from None
    try:
        cert.verify_directly_issued_by(ca)
    except (InvalidSignature, ValueError, TypeError):
        raise KeystoreError(f"{ident.member}: certificate {ident.cert} is not issued by the society's CA "
                            f"{ident.ca}") from None
    now = dt.datetime.now(dt.timezone.utc)
    if now < cert.not_valid_before_utc:
        raise KeystoreError(f"{ident.member}: certificate not valid before {cert.not_valid_before_utc:%Y-%m-%d %H:%M} "
                            f"UTC (is this clock behind?)")
    if now > cert.not_valid_after_utc:
        raise KeystoreError(f"{ident.member}: certificate expired {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC")
    cns = [a.value for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)]
    if cns != [ident.member]:
        raise KeystoreError(f"{ident.member}: certificate's common name is {cns}, not {ident.member}")
    if key.public_key().public_numbers() != cert.public_key().public_numbers():
        raise KeystoreError(f"{ident.member}: {ident.key} is not the key of {ident.cert}")
    if store is not None and store.roster().is_revoked(ident.member):
        raise KeystoreError(f"{ident.member} is revoked in the society's roster")


def probe(endpoint: str, ident: Identity | None, timeout_s: float = 2.0) -> str:
    """One TLS handshake to ``endpoint`` (``tls/HOST:PORT``) as ``ident`` (None: no certificate).

    Returns ``"ok"`` or the reason the handshake failed, in a few words.
    """
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    host = host.strip("[]")
    try:
        sock = socket.create_connection((host, int(port)), timeout=timeout_s)
    except (OSError, ValueError) as exc:
        return f"nothing accepts connections at {addr} ({exc.strerror or exc})"
    if proto != "tls":
        sock.close()
        return f"{endpoint} is not a TLS endpoint: a secured society's routers listen on tls/"
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        if ident is not None:
            ctx.load_verify_locations(str(ident.ca))
            ctx.load_cert_chain(str(ident.cert), str(ident.key))
        else:
            ctx.check_hostname = False
            ctx.verify_mode = ssl.CERT_NONE
        with ctx.wrap_socket(sock, server_hostname=host) as tls:
            # TLS 1.3 sends the server's verdict on our certificate after the handshake: read for it
            tls.settimeout(timeout_s)
            try:
                tls.recv(1)
            except socket.timeout:
                pass
            return "ok"
    except ssl.SSLCertVerificationError as exc:
        return f"the router's certificate does not verify against our CA ({exc.verify_message})"
    except ssl.SSLError as exc:
        reason = exc.reason or str(exc)
        if "UNKNOWN_CA" in reason or "BAD_CERTIFICATE" in reason or "CERTIFICATE_REQUIRED" in reason \
                or "DECRYPT_ERROR" in reason:
            return f"the router refused our certificate ({reason.lower()}): not issued by its CA, or none given"
        if "WRONG_VERSION_NUMBER" in reason or "RECORD_LAYER" in reason:
            return f"{addr} does not speak TLS ({reason.lower()})"
        return f"TLS handshake failed: {reason.lower()}"
    except (ConnectionResetError, BrokenPipeError, socket.timeout, OSError) as exc:
        return f"the router closed the handshake ({exc.__class__.__name__}): it refused our certificate"
    finally:
        sock.close()


def explain_refusal(endpoint: str, ident: Identity, store: Keystore | None = None) -> str:
    """A one-line reason for Zenoh's "Unable to connect" to ``endpoint`` as ``ident``."""
    try:
        check_identity(ident, store)
    except KeystoreError as exc:
        return str(exc)
    said = probe(endpoint, ident)
    if said == "ok":
        return (f"the TLS handshake to {endpoint} as {ident.member} succeeds: the router is up and accepts "
                f"our certificate; Zenoh refused at its own protocol (another society's router?)")
    return said
