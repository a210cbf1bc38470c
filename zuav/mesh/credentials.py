"""A run's nodes and their keys: principals, the roster, the pair keys, the files.

Principals
----------
``env``, ``supervisor`` and ``uav/<j>`` (the agent of UAV j, j in 0..n-1). The router
runs no zuav logic and has none.

Pair keys
---------
Every two nodes of a run share a 32-byte pair key: the env and each other node (derived
from the env's master, which only the env holds), the supervisor and each UAV (from the
supervisor's master), and each two UAVs (dealt from a master used once and kept
nowhere). A node's file holds its masters and its pair keys; no node holds another
pair's key. Each pair key gives two directional keys (HMAC-SHA256 of the pair key over
``a>b``), so a tag one end makes toward the other is never the other end's.

Files
-----
`make_run_credentials` writes ``<run dir>/keys/{env,supervisor,uav-<j>}.key`` (the
folder 0700, the files 0600), one JSON object each (`Identity.to_json`). `load` reads
one. The crypto is libsodium's Ed25519 and ChaCha20-Poly1305 (`zuav.mesh.crypto`) and
hashlib's BLAKE2b and HMAC: no hand-made primitive here.
"""

from __future__ import annotations

import base64
import hmac
import json
import os
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from zuav.errors import InputError
from zuav.mesh import keys
from zuav.mesh.crypto import SigningKey, VerifyKey

if TYPE_CHECKING:
    from zuav.mesh.identity import Identity

__all__ = ["ENV", "SUPERVISOR", "Roster", "credential_path", "directed", "generate",
           "link_key", "load", "make_run_credentials", "pair_key", "principal_code",
           "principal_name", "principals", "supervisor_key"]

ENV = 0xFFFFFFFF
"""Signer code of the env."""
SUPERVISOR = 0xFFFFFFFE
"""Signer code of the supervisor."""
KEY_LEN = 32
FORMAT = 2
"""Version of the credential file."""

def principal_name(code: int) -> str:
    return "env" if code == ENV else "supervisor" if code == SUPERVISOR else f"uav/{code}"


def principal_code(name: str) -> int:
    if name == "env":
        return ENV
    if name == "supervisor":
        return SUPERVISOR
    role, _, j = name.partition("/")
    if role != "uav" or not j.isdigit() or str(int(j)) != j:
        raise ValueError(f"not a principal: {name!r} (env, supervisor or uav/<j>)")
    return int(j)


def _b64(b: bytes) -> str:
    return base64.b64encode(b).decode("ascii")


def _unb64(s: Any, what: str, size: int) -> bytes:
    try:
        b = base64.b64decode(s, validate=True)
    except (ValueError, TypeError):
        raise InputError(f"{what} is not base64") from None
    if len(b) != size:
        raise InputError(f"{what} is {len(b)} bytes, expected {size}")
    return b


@dataclass(frozen=True)
class Roster:
    """The public keys of one run's nodes."""

    run: str
    env: bytes
    supervisor: bytes
    uavs: tuple[bytes, ...]

    def __post_init__(self) -> None:
        keys_ = {ENV: self.env, SUPERVISOR: self.supervisor,
                 **dict(enumerate(self.uavs))}
        object.__setattr__(self, "_keys", {c: VerifyKey(k)
                                           for c, k in keys_.items()})

    def key(self, code: int) -> VerifyKey | None:
        return self._keys.get(code)  # type: ignore[attr-defined]

    def codes(self) -> list[int]:
        """Every node's code: the env, the supervisor, the UAVs."""
        return [ENV, SUPERVISOR, *range(len(self.uavs))]

    def to_dict(self) -> dict[str, Any]:
        return {"env": _b64(self.env), "supervisor": _b64(self.supervisor),
                "uavs": [_b64(k) for k in self.uavs]}

    @classmethod
    def from_dict(cls, run: str, d: Any, what: str) -> Roster:
        if not isinstance(d, dict) or not isinstance(d.get("uavs"), list):
            raise InputError(f"{what}: the roster is not a map with a uavs list")
        return cls(run, _unb64(d.get("env"), f"{what}: roster env", 32),
                   _unb64(d.get("supervisor"), f"{what}: roster supervisor", 32),
                   tuple(_unb64(k, f"{what}: roster uav {j}", 32)
                         for j, k in enumerate(d["uavs"])))



def link_key(master: bytes, run: str, peer: int) -> bytes:
    """The pair key of the env and node `peer` (a UAV id or `SUPERVISOR`), from the
    env's master."""
    return hmac.digest(master, f"zuav link\0{run}\0{principal_name(peer)}".encode(),
                       "sha256")


def supervisor_key(master: bytes, run: str, uav: int) -> bytes:
    """The pair key of the supervisor and UAV `uav`, from the supervisor's master."""
    return hmac.digest(master, f"zuav supervisor\0{run}\0{uav}".encode(), "sha256")


def pair_key(master: bytes, run: str, a: int, b: int) -> bytes:
    """The pair key of UAVs a and b (either order), from the dealer's master."""
    lo, hi = min(a, b), max(a, b)
    return hmac.digest(master, f"zuav pair\0{run}\0{lo}\0{hi}".encode(), "sha256")


def directed(pair: bytes, a: int, b: int) -> bytes:
    """The key of node a toward node b, from their pair key."""
    return hmac.digest(pair, b"zuav dir\0" + struct.pack(">II", a, b), "sha256")


def generate(run: str, uavs: int) -> dict[str, Identity]:
    """Fresh credentials of every node of a run of `uavs` UAVs, by principal."""
    from zuav.mesh.identity import Identity
    names = ["env", "supervisor", *(f"uav/{j}" for j in range(uavs))]
    sks = {n: SigningKey.generate() for n in names}
    pub = {n: k.public.raw for n, k in sks.items()}
    roster = Roster(run, pub["env"], pub["supervisor"],
                    tuple(pub[f"uav/{j}"] for j in range(uavs)))
    env_master, sup_master = os.urandom(KEY_LEN), os.urandom(KEY_LEN)
    dealer = os.urandom(KEY_LEN)  # the UAV pairs' master: used here, kept nowhere
    out = {"env": Identity(run, "env", sks["env"], roster, env_master),
           "supervisor": Identity(run, "supervisor", sks["supervisor"], roster, sup_master,
                                  {ENV: link_key(env_master, run, SUPERVISOR)})}
    for j in range(uavs):
        pairs = {ENV: link_key(env_master, run, j),
                 SUPERVISOR: supervisor_key(sup_master, run, j),
                 **{k: pair_key(dealer, run, j, k) for k in range(uavs) if k != j}}
        out[f"uav/{j}"] = Identity(run, f"uav/{j}", sks[f"uav/{j}"], roster, None, pairs)
    return out


def credential_path(run_dir: str | Path, principal: str) -> Path:
    """``<run dir>/keys/<env|supervisor|uav-j>.key``."""
    return Path(run_dir) / "keys" / (principal.replace("/", "-") + ".key")


def _current(path: Path) -> bool:
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("zuav_credentials") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def make_run_credentials(run_dir: str | Path, run: str, uavs: int,
                         fresh: bool = False) -> list[Path]:
    """Write the credentials of every node of the run into ``<run dir>/keys/`` unless
    they are there already (of this format), or with `fresh`, anew (a resumed run: what
    the earlier processes signed is then refused, so nothing of theirs can be replayed
    into it). Returns the files."""
    folder = Path(run_dir) / "keys"
    names = ["env", "supervisor", *(f"uav/{j}" for j in range(uavs))]
    paths = [credential_path(run_dir, n) for n in names]
    if not fresh and all(p.exists() and _current(p) for p in paths):
        return paths
    folder.mkdir(mode=0o700, exist_ok=True)
    os.chmod(folder, 0o700)
    for n, ident in generate(run, uavs).items():
        ident.write(credential_path(run_dir, n))
    return paths


def load(path: str | Path, *, run: str | None = None,
         principal: str | None = None) -> Identity:
    """Read a credential file; `InputError` (one line) if it is unusable, of another
    run or of another node than `principal`."""
    from zuav.mesh.identity import Identity

    p = Path(path)
    what = f"credential file {p}"
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{what} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{what} cannot be read: {e}") from None
    if isinstance(d, dict) and d.get("zuav_credentials") == 1:
        raise InputError(f"{what} was made by an older zuav: make the run's credentials "
                         "anew (`zuav up --resume` does)")
    if not isinstance(d, dict) or d.get("zuav_credentials") != FORMAT:
        raise InputError(f"{what} is not a zuav credential file (format {FORMAT})")
    r, who = d.get("run"), d.get("principal")
    if not keys.is_valid_run(r) or not isinstance(who, str):
        raise InputError(f"{what}: no valid run id and principal")
    if run is not None and r != run:
        raise InputError(f"{what} belongs to run {r!r}, not {run!r}")
    if principal is not None and who != principal:
        raise InputError(f"{what} is {who}'s, not {principal}'s")
    try:
        principal_code(who)
    except ValueError as e:
        raise InputError(f"{what}: {e}") from None
    sk = SigningKey(_unb64(d.get("private_key"), f"{what}: private_key", 32))
    master = None if d.get("master") is None else _unb64(d["master"], f"{what}: master",
                                                         KEY_LEN)
    given = d.get("pairs") or {}
    if not isinstance(given, dict):
        raise InputError(f"{what}: pairs is not a map")
    pairs = {}
    for name, k in given.items():
        try:
            code = principal_code(name)
        except ValueError as e:
            raise InputError(f"{what}: pairs: {e}") from None
        pairs[code] = _unb64(k, f"{what}: pairs[{name}]", KEY_LEN)
    return Identity(r, who, sk, Roster.from_dict(r, d.get("roster"), what), master, pairs)


def principals(uavs: int) -> Iterable[str]:
    yield "env"
    yield "supervisor"
    yield from (f"uav/{j}" for j in range(uavs))
