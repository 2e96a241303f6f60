"""The outside implementation's side: the exchange format an engine's own SSR reads and writes
(`exchange`) and the gate that scores its images (`gate`)."""
