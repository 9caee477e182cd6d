"""How a master reaches the ECU over XCP on CAN: identifiers, and the seed & key that guards writes.

Identifiers: commands to the ECU on 0x6F0, its responses, events and DAQ data
on 0x6F1 (11-bit). Both lie above every id of ``acc.dbc`` (0x100-0x302), so XCP
traffic always loses arbitration to the control frames; ``dbc/xcp.dbc`` names
them for trace tools. Both are options of the ECU and of ``acc-hil xcp``.

Seed & key: CAL/PAG and DAQ (and STIM, which this ECU does not offer) are locked
after CONNECT; GET_SEED gives 6 random bytes, and the key is the first 6 bytes of
HMAC-SHA256(secret, resource byte + seed). The secret is read from the file
``--xcp-secret-file`` names, else from ``ACC_HIL_XCP_SECRET``; with neither, the
development secret :data:`DEV_SECRET` is used and the process warns once. This is
access control against mistakes (a master attached to the wrong bench, a script
with the wrong A2L), not security: 48 bits of key over an unauthenticated bus,
with a secret that both sides keep in clear. XCP belongs on a private bus.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import sys
from pathlib import Path

import click

from hilbase.errors import UserError

CMD_ID = 0x6F0   # master -> ECU: CTO commands
RES_ID = 0x6F1   # ECU -> master: responses, errors, events, DAQ DTOs
SEED_LENGTH = KEY_LENGTH = 6  # one GET_SEED answer and one UNLOCK on classic CAN
DEV_SECRET = b"acc-hil development secret: not for a shared bus"
SECRET_ENV = "ACC_HIL_XCP_SECRET"
_warned = False


def check_id(text: str, can_id: int) -> int:
    if not 0 <= can_id <= 0x7FF:
        raise UserError(f"{text} is not an 11-bit CAN id (0x000-0x7FF)")
    return can_id


def secret(secret_file: str | os.PathLike | None = None, who: str = "xcp") -> bytes:
    """The seed & key secret: the file's bytes (surrounding whitespace stripped), else the environment's, else the
    development secret (with a one-time warning on stderr)."""
    global _warned
    if secret_file is not None:
        try:
            value = Path(secret_file).read_bytes().strip()
        except OSError as e:
            raise UserError(f"cannot read the XCP secret file {secret_file}: {e.strerror or e}") from None
        if not value:
            raise UserError(f"the XCP secret file {secret_file} is empty")
        return value
    env = os.environ.get(SECRET_ENV, "")
    if env:
        return env.encode()
    if not _warned:
        _warned = True
        print(f"warning: {who}: no XCP secret set ({SECRET_ENV} or --xcp-secret-file): using the documented "
              f"development secret; keep XCP on a private bus", file=sys.stderr, flush=True)
    return DEV_SECRET


def key_for(secret_bytes: bytes, resource: int, seed: bytes) -> bytes:
    """The key that unlocks ``resource`` (an XCP resource bit) for this seed."""
    return hmac.new(secret_bytes, bytes([resource]) + bytes(seed), hashlib.sha256).digest()[:KEY_LENGTH]


def _can_id(_ctx, param, value: str) -> int:
    try:
        return check_id(value, int(value, 0))
    except ValueError:
        raise click.BadParameter(f"'{value}' is not a CAN id (e.g. 0x6F0)") from None
    except UserError as e:
        raise click.BadParameter(str(e)) from None


def xcp_options(f):
    """--xcp-cmd-id, --xcp-res-id, --xcp-secret-file: the same on the ECU and on the master."""
    f = click.option("--xcp-secret-file", type=click.Path(dir_okay=False), default=None,
                     help=f"File holding the seed & key secret (else ${SECRET_ENV}, else the development secret).")(f)
    f = click.option("--xcp-res-id", default=hex(RES_ID), show_default=True, callback=_can_id,
                     help="CAN id of the ECU's XCP responses and DAQ data.")(f)
    f = click.option("--xcp-cmd-id", default=hex(CMD_ID), show_default=True, callback=_can_id,
                     help="CAN id of XCP commands to the ECU.")(f)
    return f
