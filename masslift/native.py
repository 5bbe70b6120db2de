"""Loading order of native libraries that share a process with MuJoCo's EGL renderer.

Mesa's software renderer (llvmpipe) is opened with ``RTLD_GLOBAL`` and brings the system's
``libLLVM`` into the process's global symbol scope. Triton (which torchvision pulls in through
``torch._dynamo``) links its own, different LLVM statically into ``libtriton.so``; loaded after
a GL context exists, its LLVM symbols bind to Mesa's copy and its static initialisers crash the
process with SIGSEGV, without a message. Loading ``libtriton.so`` with ``RTLD_DEEPBIND`` first
makes it bind to its own LLVM whatever is loaded already; the later ``import triton`` reuses
that handle. Loading it before any GL context exists (or not at all) is safe without this.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import sys
from pathlib import Path


def load_triton_with_its_own_llvm() -> bool:
    """Preload Triton's compiled core with ``RTLD_DEEPBIND``; True if this call loaded it.

    A no-op where Triton is not installed, is imported already, or ``RTLD_DEEPBIND`` does not
    exist (not Linux/glibc); call it before anything imports torchvision or ``torch._dynamo``.
    """
    deepbind = getattr(os, "RTLD_DEEPBIND", None)
    if deepbind is None or "triton" in sys.modules:
        return False
    spec = importlib.util.find_spec("triton")
    if spec is None or not spec.submodule_search_locations:
        return False
    library = Path(next(iter(spec.submodule_search_locations))) / "_C" / "libtriton.so"
    if not library.is_file():
        return False
    ctypes.CDLL(str(library), mode=os.RTLD_NOW | os.RTLD_LOCAL | deepbind)
    return True
