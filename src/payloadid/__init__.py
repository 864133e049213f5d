"""payloadid: identify the payload an industrial robot carries from its joint signals."""

from payloadid.errors import PayloadIDError

__version__ = "0.1.0"
__all__ = ["PayloadIDError", "__version__"]
