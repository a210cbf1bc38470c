"""The two primitives of the mesh's seals: Ed25519 signatures and ChaCha20-Poly1305.

Both are libsodium's, through PyNaCl's bindings (the Python Cryptographic Authority's, as
`cryptography` is): on this project's machines libsodium checks an Ed25519 signature in
about half the time OpenSSL takes (63 us against 121) and makes one in two thirds (24 us
against 37); docs/performance.md, "Seals and signatures". Ed25519 is deterministic
(RFC 8032): the same seed signs the same bytes the same way in both, so credential files
and signatures are the same as with OpenSSL.

This module only names the calls the mesh makes; `zuav.mesh.identity` decides what is
signed, sealed and checked.
"""

from __future__ import annotations

import os

from nacl import bindings as _na
from nacl.exceptions import BadSignatureError, CryptoError

__all__ = ["KEY_BYTES", "SIG_BYTES", "Aead", "BadSeal", "BadSignature", "SigningKey",
           "VerifyKey"]

KEY_BYTES = 32
"""An Ed25519 seed (the private key's file form) or public key, bytes."""
SIG_BYTES = 64
"""An Ed25519 signature, bytes."""


class BadSignature(Exception):
    """A signature that is not the key's over those bytes (or not 64 bytes)."""


class BadSeal(Exception):
    """A ChaCha20-Poly1305 ciphertext that does not open under that key, nonce and data."""


class VerifyKey:
    """An Ed25519 public key."""

    __slots__ = ("raw",)

    def __init__(self, raw: bytes) -> None:
        if len(raw) != KEY_BYTES:
            raise ValueError(f"an Ed25519 public key is {KEY_BYTES} bytes, not {len(raw)}")
        self.raw = bytes(raw)

    def verify(self, sig: bytes, data: bytes) -> None:
        """Return if `sig` is this key's signature of `data`; raise `BadSignature`."""
        if len(sig) != SIG_BYTES:
            raise BadSignature
        try:
            _na.crypto_sign_open(sig + data, self.raw)
        except BadSignatureError:
            raise BadSignature from None


class SigningKey:
    """An Ed25519 private key, from its 32-byte seed."""

    __slots__ = ("_sk", "public", "raw")

    def __init__(self, seed: bytes) -> None:
        if len(seed) != KEY_BYTES:
            raise ValueError(f"an Ed25519 private key is {KEY_BYTES} bytes, not {len(seed)}")
        self.raw = bytes(seed)
        """The seed: what a credential file holds."""
        pk, self._sk = _na.crypto_sign_seed_keypair(self.raw)
        self.public = VerifyKey(pk)

    @classmethod
    def generate(cls) -> SigningKey:
        return cls(os.urandom(KEY_BYTES))

    def sign(self, data: bytes) -> bytes:
        """The 64-byte signature of `data`."""
        return _na.crypto_sign(data, self._sk)[:SIG_BYTES]


class Aead:
    """ChaCha20-Poly1305 (IETF: a 12-byte nonce, a 16-byte tag after the ciphertext)."""

    __slots__ = ("_key",)

    def __init__(self, key: bytes) -> None:
        if len(key) != 32:
            raise ValueError("a ChaCha20-Poly1305 key is 32 bytes")
        self._key = bytes(key)

    def encrypt(self, nonce: bytes, data: bytes, aad: bytes) -> bytes:
        return _na.crypto_aead_chacha20poly1305_ietf_encrypt(data, aad, nonce, self._key)

    def decrypt(self, nonce: bytes, sealed: bytes, aad: bytes) -> bytes:
        """The plaintext; `BadSeal` if `sealed` was not made under this key, nonce and
        data."""
        try:
            return _na.crypto_aead_chacha20poly1305_ietf_decrypt(sealed, aad, nonce,
                                                                 self._key)
        except CryptoError:
            raise BadSeal from None
