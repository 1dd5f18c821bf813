from . import errors as errors
from ._binpick import *  # noqa: F403
from ._binpick import __version__ as __version__, built_with_torch as built_with_torch
from .errors import Error as Error, FileError as FileError, FormatError as FormatError, InvalidInput as InvalidInput

def from_open3d(pcd: object) -> Cloud: ...  # noqa: F405
def to_open3d(cloud: Cloud) -> object: ...  # noqa: F405
