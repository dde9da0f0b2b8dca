"""The XCP seed-and-key function of the firmware's slave (C: ``xcp_key`` in ``xcp.c``).

pyxcp takes it as is: in a pyxcp configuration file::

    from firmware_model.xcp_key import seed_n_key
    c.General.seed_n_key_function = seed_n_key

``seed_n_key(resource, seed)`` is pure: the key of a 4-byte seed for one resource
(``RESOURCE_CAL_PAG`` 0x01 or ``RESOURCE_DAQ`` 0x04, the XCP resource bits), 4 bytes.
The algorithm is public, so the lock keeps out a babbler or a confused tool (a random
key passes with probability 2**-32 per seed, and every wrong key relocks and needs a
new seed), not an attacker who reads this file:

    x = seed (little-endian uint32) XOR SECRET[resource]
    x = x * 0x9E3779B1 mod 2**32;  x ^= x >> 15
    x = x * 0x85EBCA77 mod 2**32;  x ^= x >> 13
    key = x, little-endian, 4 bytes

Scaling and overflow: every product is reduced mod 2**32, as ``uint32_t`` does in C.
"""

__all__ = [
    "KEY_LEN",
    "RESOURCE_CAL_PAG",
    "RESOURCE_DAQ",
    "SECRETS",
    "SEED_LEN",
    "seed_n_key",
    "xcp_key",
]

RESOURCE_CAL_PAG = 0x01  # XCP resource bit: calibration and paging
RESOURCE_DAQ = 0x04  # XCP resource bit: data acquisition
SEED_LEN = 4  # bytes: one CAN response carries the length byte and the seed
KEY_LEN = 4  # bytes

U32 = 0xFFFFFFFF
SECRETS = {RESOURCE_CAL_PAG: 0x544C464D, RESOURCE_DAQ: 0x44415121}  # "TLFM", "DAQ!"


def xcp_key(resource: int, seed: int) -> int:
    """The key of a seed as ``uint32_t`` (C: ``xcp_key``); 0 for a resource without a lock."""
    if resource == RESOURCE_CAL_PAG:
        x = seed ^ SECRETS[RESOURCE_CAL_PAG]  # uint32_t
    elif resource == RESOURCE_DAQ:
        x = seed ^ SECRETS[RESOURCE_DAQ]
    else:
        return 0
    x = (x * 0x9E3779B1) & U32
    x = x ^ (x >> 15)
    x = (x * 0x85EBCA77) & U32
    x = x ^ (x >> 13)
    return x


def seed_n_key(resource: int, seed: bytes) -> bytes:
    """pyxcp's ``seed_n_key_function``: the key bytes for ``seed`` and ``resource``.

    Raises
    ------
    ValueError
        If the seed is not ``SEED_LEN`` bytes or the resource is not one the slave locks.
    """
    if len(seed) != SEED_LEN:
        raise ValueError(f"seed has {len(seed)} bytes, the firmware's slave sends {SEED_LEN}")
    if resource not in SECRETS:
        raise ValueError(
            f"resource 0x{resource:02X} is not locked by the firmware's slave "
            f"(CAL_PAG 0x{RESOURCE_CAL_PAG:02X}, DAQ 0x{RESOURCE_DAQ:02X})"
        )
    return xcp_key(resource, int.from_bytes(seed, "little")).to_bytes(KEY_LEN, "little")
