"""Publishing: a dataset as a bundle a stranger can trust (card, checksums, weights), verified."""

from dynshift.publishing.bundle import (
    PublishConfig,
    check_remote,
    describe,
    publish,
    upload,
    verify,
)

__all__ = ["PublishConfig", "check_remote", "describe", "publish", "upload", "verify"]
