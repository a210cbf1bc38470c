"""The mesh's two primitives (`zuav.mesh.crypto`): Ed25519 as RFC 8032 gives it, so the
credential files and signatures of any Ed25519 implementation are the same, and an AEAD
whose seal opens only under its own key, nonce and data."""

from __future__ import annotations

import pytest

from zuav.mesh.crypto import Aead, BadSeal, BadSignature, SigningKey, VerifyKey

# RFC 8032, section 7.1, TEST 1 (the empty message) and TEST 2 (one byte, 0x72).
SEED_1 = bytes.fromhex("9d61b19deffd5a60ba844af492ec2cc44449c5697b326919703bac031cae7f60")
PUB_1 = bytes.fromhex("d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a")
SIG_1 = bytes.fromhex("e5564300c360ac729086e2cc806e828a84877f1eb8e5d974d873e06522490155"
                      "5fb8821590a33bacc61e39701cf9b46bd25bf5f0595bbe24655141438e7a100b")
SEED_2 = bytes.fromhex("4ccd089b28ff96da9db6c346ec114e0f5b8a319f35aba624da8cf6ed4fb8a6fb")
PUB_2 = bytes.fromhex("3d4017c3e843895a92b70aa74d1b7ebc9c982ccf2ec4968cc0cd55f12af4660c")
SIG_2 = bytes.fromhex("92a009a9f0d4cab8720e820b5f642540a2b27b5416503f8fb3762223ebdb69da"
                      "085ac1e43e15996e458f3613d0f11d8c387b2eaeb4302aeeb00d291612bb0c00")


@pytest.mark.parametrize("seed, pub, msg, sig", [(SEED_1, PUB_1, b"", SIG_1),
                                                 (SEED_2, PUB_2, b"\x72", SIG_2)])
def test_ed25519_is_rfc_8032s(seed: bytes, pub: bytes, msg: bytes, sig: bytes) -> None:
    sk = SigningKey(seed)
    assert sk.raw == seed and sk.public.raw == pub
    assert sk.sign(msg) == sig
    VerifyKey(pub).verify(sig, msg)


def test_a_signature_holds_for_its_key_and_bytes_only() -> None:
    a, b = SigningKey.generate(), SigningKey.generate()
    sig = a.sign(b"obs 3")
    a.public.verify(sig, b"obs 3")
    for key, data, s in [(b.public, b"obs 3", sig), (a.public, b"obs 4", sig),
                         (a.public, b"obs 3", sig[:-1] + bytes([sig[-1] ^ 1])),
                         (a.public, b"obs 3", sig[:63]), (a.public, b"obs 3", b"")]:
        with pytest.raises(BadSignature):
            key.verify(s, data)
    with pytest.raises(ValueError):
        SigningKey(b"short")
    with pytest.raises(ValueError):
        VerifyKey(bytes(31))


def test_a_seal_opens_under_its_key_nonce_and_data_only() -> None:
    key, other = bytes(range(32)), bytes(32)
    nonce = bytes(12)
    sealed = Aead(key).encrypt(nonce, b"weights", b"aad")
    assert b"weights" not in sealed and len(sealed) == len(b"weights") + 16
    assert Aead(key).decrypt(nonce, sealed, b"aad") == b"weights"
    for k, n, s, aad in [(other, nonce, sealed, b"aad"), (key, bytes([1]) * 12, sealed, b"aad"),
                         (key, nonce, sealed, b"dad"),
                         (key, nonce, bytes([sealed[0] ^ 1]) + sealed[1:], b"aad")]:
        with pytest.raises(BadSeal):
            Aead(k).decrypt(n, s, aad)
