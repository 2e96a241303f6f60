"""An optional video metric for camera paths: ColorVideoVDP's JOD (Mantiuk et al.
2024, the `cvvdp` package, which pulls PyTorch) of a method's frame sequence against the
reference's, both as display-encoded sRGB composites (`metrics.tonemap`) on a standard
full-HD display. JOD 10 is indistinguishable from the reference; lower is worse. The suite's own
temporal metrics (`temporal`) stand without it.
"""
from __future__ import annotations

import numpy as np

from ..base.errors import SSCTError

INSTALL = "pip install 'ssct-eval[video]' (ColorVideoVDP; it pulls PyTorch)"


def available() -> bool:
    """Whether ColorVideoVDP imports here."""
    try:
        import pycvvdp  # noqa: F401
    except ImportError:
        return False
    return True


def jod(test_frames, ref_frames, fps: float = 30.0, display: str = "standard_fhd") -> float:
    """ColorVideoVDP's JOD of `test_frames` against `ref_frames` (F x H x W x 3 display-encoded
    sRGB in [0, 1], or lists of H x W x 3), on the CPU at `fps` frames a second."""
    try:
        import pycvvdp
        import torch
    except ImportError:
        raise SSCTError(f"the JOD video metric needs ColorVideoVDP: {INSTALL}") from None
    t, r = (np.clip(np.asarray(x, np.float32), 0.0, 1.0) for x in (test_frames, ref_frames))
    if t.shape != r.shape or t.ndim != 4 or t.shape[-1] != 3:
        raise SSCTError(f"jod: test and reference must be equal F x H x W x 3 sequences, got {t.shape} and {r.shape}")
    metric = pycvvdp.cvvdp(display_name=display, device=torch.device("cpu"), quiet=True)
    q, _ = metric.predict(torch.from_numpy(t), torch.from_numpy(r), dim_order="FHWC", frames_per_second=float(fps))
    return float(q)


def path_jod(prepared, score, exposure: float = 0.0, fps: float = 30.0) -> float:
    """JOD of one PathScore's composites against the path's reference composites."""
    from .metrics import tonemap
    test = [tonemap(fr.base + img, exposure) for fr, img in zip(prepared.frames, score.reflections)]
    ref = [tonemap(fr.base + fr.reference.radiance, exposure) for fr in prepared.frames]
    return jod(test, ref, fps)
