"""The plumbing every stage stands on: errors, files and EXR I/O, content keys, the Dr.Jit
variant, precision and array types, the LLVM target and its probe, CPU-independent vector math,
the settings records (`settings`), the timing harness (`timing`), the sRGB curve (`srgb`) and the
code version (`version`). Imports nothing at load time."""
