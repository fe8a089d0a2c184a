"""The deployment's signer as the service opens it: the key directory of the settings, created if allowed."""

from __future__ import annotations

import logging

from utm.settings import Settings
from utm.signing import keyring
from utm.signing.errors import KeyringError
from utm.signing.jws import KeyringSigner
from utm.signing.keyring import KEYRING_FILE
from utm.signing.settings import SigningSettings

__all__ = ["open_signer"]

logger = logging.getLogger(__name__)


def open_signer(settings: Settings, signing: SigningSettings | None = None) -> KeyringSigner:
    """The :class:`KeyringSigner` of ``UTM_SIGNING_KEYS_DIR`` (default ``<data_dir>/signing``).

    Without a keyring there, one is created with a first key when
    ``UTM_SIGNING_AUTO_INIT`` is true (the default: ``make run`` and tests need
    no step), else :class:`KeyringError` says how to make one.
    """
    signing = signing if signing is not None else SigningSettings()
    directory = signing.resolved_keys_dir(settings)
    if not (directory / KEYRING_FILE).exists():
        if not signing.auto_init:
            raise KeyringError(
                f"no signing keyring in {directory}: run `utm signing init` (UTM_SIGNING_AUTO_INIT=false)"
            )
        try:
            ring = keyring.init(directory)
            logger.warning("created signing keyring %s with key %s (ES256)", directory, ring.current.kid)
        except KeyringError:
            if not (directory / KEYRING_FILE).exists():
                raise
            # another process starting at the same moment made it first: use theirs
    return KeyringSigner(directory, issuer=signing.resolved_issuer(settings))
