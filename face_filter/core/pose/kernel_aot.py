"""Ahead-of-time build of ``pose.kernel`` (numba.pycc): one C extension with every kernel, so a
process runs the compiled pose filters without importing numba or loading its cache (the JIT
path costs ≈ 1-3 s at a node's first message: numba's import and its code generator's set-up).

    python -m face_filter.core.pose.kernel_aot      (``make venv`` runs it)

writes ``_pose_kernel_aot*.so`` beside this module and ``_pose_kernel_aot.sha256``, the hash of
``pose.kernel.py`` and ``pose.kernel_ukf.py`` it was built from. :func:`load` returns the
extension only when that hash is the sources' (a stale build is ignored: the JIT kernels run),
else None. The signatures below
are the only argument types the extension accepts (C-contiguous float64 arrays, a bool mask);
``pose.compiled`` passes exactly these.
"""

from __future__ import annotations

import hashlib
import importlib
import sys
from pathlib import Path

MODULE = "_pose_kernel_aot"
HERE = Path(__file__).resolve().parent
HASH_FILE = HERE / f"{MODULE}.sha256"

_X, _P, _Z, _M, _V = "f8[:,::1]", "f8[:,:,::1]", "f8[:,:,::1]", "f8[:,::1]", "f8[::1]"
_B = "b1[::1]"
#: The kernels of each source module (their names are the extension's).
KERNELS = {
    "kernel": (
        "ekf_predict",
        "ekf_update_3d",
        "ekf_update_2d",
        "landmark_estimates",
        "noise_terms",
    ),
    "kernel_ukf": ("ukf_predict", "ukf_update_3d", "ukf_update_2d"),
}
SIGNATURES = {
    "ekf_predict": f"i8({_X}, {_P}, f8, f8, f8, {_B})",
    "ekf_update_3d": f"i8({_X}, {_P}, {_Z}, {_M}, {_V}, {_V}, {_B}, {_V})",
    "ekf_update_2d": f"i8({_X}, {_P}, {_Z}, {_M}, {_V}, {_V}, {_V}, {_B}, {_V})",
    "ukf_predict": f"i8({_X}, {_P}, f8, f8, f8, {_V}, {_V}, f8, {_B})",
    "ukf_update_3d": f"i8({_X}, {_P}, {_Z}, {_M}, {_V}, {_V}, {_V}, {_V}, f8, {_B}, {_V})",
    "ukf_update_2d": f"i8({_X}, {_P}, {_Z}, {_M}, {_V}, {_V}, {_V}, {_V}, {_V}, f8, {_B}, {_V})",
    "landmark_estimates": f"i8({_X}, {_P}, {_M}, {_P}, {_P})",
    "noise_terms": f"i8({_Z}, f8, f8, f8, {_V}, {_V})",
}


def source_hash() -> str:
    """sha256 of the kernels' sources, ``pose.kernel.py`` then ``pose.kernel_ukf.py`` (the
    build's key)."""
    digest = hashlib.sha256()
    for module in KERNELS:
        digest.update((HERE / f"{module}.py").read_bytes())
    return digest.hexdigest()


def load():
    """The built extension if it matches the kernels' sources, else None."""
    try:
        if HASH_FILE.read_text().strip() != source_hash():
            return None
        return importlib.import_module(f"face_filter.core.pose.{MODULE}")
    except (OSError, ImportError):
        return None


def build(output_dir: Path = HERE) -> Path:
    """Compile every kernel of :data:`SIGNATURES` into ``output_dir``; returns the hash file."""
    from numba.pycc import CC

    cc = CC(MODULE)
    cc.output_dir = str(output_dir)
    cc.verbose = False
    for module, names in KERNELS.items():
        source = importlib.import_module(f"face_filter.core.pose.{module}")
        for name in names:
            cc.export(name, SIGNATURES[name])(getattr(source, name).py_func)
    cc.compile()
    hash_file = Path(output_dir) / HASH_FILE.name
    hash_file.write_text(source_hash() + "\n")
    return hash_file


if __name__ == "__main__":
    print(f"built {build()}", file=sys.stderr)
