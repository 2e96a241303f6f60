"""The CI checks: the case catalogue and its inputs (`case_inputs`), golden outputs (`golden`),
thresholds measured across reference seeds and LLVM targets (`thresholds`) and the renderer's
statistical checks (`render_check`)."""
