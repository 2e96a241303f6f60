"""Did a reference reach its target noise? One record read from a reference's `info`
(`status`), the one warning line for one that stopped at its spp cap above the target
(`warning`), the sweep rows' two columns (`row_columns`, `COLUMNS`) and how a verdict resting
on an unconverged reference says so (`mark`)."""
from __future__ import annotations

import math

UNCONVERGED = "reference unconverged"
# the sweep rows' columns (every row; a table older than them reads them as missing: unknown)
COLUMNS = ("reference_converged", "reference_noise")


def status(info: dict | None) -> dict:
    """noise_level, target, spp (the most a pixel got), spp_mean, spp_cap and converged: True,
    False, or None where `info` predates the record. No glossy pixel: converged (nothing to estimate)."""
    info = info or {}
    params = info.get("params") or {}
    noise = info.get("noise_level", info.get("mean_rel_std_error"))
    target = info.get("target_rel_error", params.get("target_rel_error"))
    conv = info.get("converged")
    if conv is None and noise is not None and target is not None:
        conv = float(noise) <= float(target)
    if info.get("glossy_pixels") == 0:
        conv = True
    return {"noise_level": None if noise is None else float(noise),
            "target": None if target is None else float(target),
            "spp": info.get("spp"), "spp_mean": info.get("spp_mean"), "spp_cap": params.get("spp_max"),
            "converged": None if conv is None else bool(conv)}


def combined(statuses: list[dict]) -> dict:
    """Several references' `status` as one (a path's frames): converged only if all are, the
    largest noise level; unknown if any is unknown and none is unconverged."""
    convs = [s["converged"] for s in statuses]
    conv = False if False in convs else None if None in convs or not convs else True
    worst = max((s for s in statuses if s["noise_level"] is not None), default=None,
                key=lambda s: s["noise_level"] / s["target"] if s["target"] else s["noise_level"])
    return {**(worst or (statuses[0] if statuses else status(None))), "converged": conv,
            "references": len(statuses), "unconverged": convs.count(False)}


def warning(st: dict) -> str | None:
    """'reference did not converge: noise 0.0735 > target 0.05 at the spp cap 4096; raise
    --spp-max or the target', or None where it converged (or nothing is known)."""
    if st.get("converged") is not False:
        return None
    noise = st.get("noise_level")
    noise = f"{noise:.3g}" if noise is not None and math.isfinite(noise) else "unknown"
    target = f"{st['target']:g}" if st.get("target") is not None else "?"
    many = st.get("unconverged", 0) > 1 or st.get("references", 1) > 1
    who = f"{st['unconverged']} of {st['references']} references" if many else "reference"
    return (f"{who} did not converge: noise {noise} > target {target} at the spp cap "
            f"{st.get('spp_cap') if st.get('spp_cap') is not None else '?'}; raise --spp-max or the target")


def row_columns(st: dict) -> dict:
    """The sweep row's columns of a reference's (or a path's combined) `status`."""
    return {"reference_converged": st["converged"], "reference_noise": st["noise_level"]}


def with_columns(df):
    """`df` with `COLUMNS` present (missing, in tables older than them, as unknown: <NA>), the
    first as a nullable boolean."""
    import pandas as pd
    df = df.copy()
    if "reference_converged" in df:
        v = df["reference_converged"]
        df["reference_converged"] = pd.array([None if pd.isna(x) else bool(x) for x in v], dtype="boolean")
    else:
        df["reference_converged"] = pd.array([None] * len(df), dtype="boolean")
    df["reference_noise"] = pd.to_numeric(df["reference_noise"], errors="coerce") if "reference_noise" in df \
        else float("nan")
    return df


def unconverged(df):
    """Boolean Series: the rows whose reference is known not to have converged."""
    if "reference_converged" not in df:
        import pandas as pd
        return pd.Series(False, index=df.index)
    return with_columns(df)["reference_converged"].eq(False).fillna(False).astype(bool)


def counts(df) -> tuple[int, int, int]:
    """(rows, rows on an unconverged reference, rows without a convergence record)."""
    if "reference_converged" not in df:
        return len(df), 0, len(df)
    c = with_columns(df)["reference_converged"]
    return len(df), int(c.eq(False).fillna(False).sum()), int(c.isna().sum())


def counts_line(df) -> str:
    """The report's sentence on its rows' references (0 stated too)."""
    n, bad, unknown = counts(df)
    old = "a table older than the `reference_converged` column"
    if n and unknown == n:
        return (f"whether they reached their target noise is not recorded for these {n} rows ({old}; "
                "each row's noise level is in `reference_rel_error`).")
    line = (f"{bad} of {n - unknown} rows{' with a record' if unknown else ''} rest on a reference "
            "that stopped at its spp cap above its target noise"
            + (" (their verdicts say 'reference unconverged'; README.md's answers leave them out)" if bad else ""))
    return line + (f"; {unknown} rows have none ({old})." if unknown else ".")


def mark(verdict: str, rests_on_unconverged: bool) -> str:
    """'Gaussian' -> 'Gaussian (reference unconverged)' where the verdict rests on such a reference."""
    return f"{verdict} ({UNCONVERGED})" if rests_on_unconverged and verdict != "-" else verdict


def base_verdict(verdict: str) -> str:
    """`mark`'s verdict without its note."""
    return verdict.removesuffix(f" ({UNCONVERGED})")
