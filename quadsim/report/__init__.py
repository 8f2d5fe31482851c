"""Reports: ``quadsim paper`` (Section 5's runs, claims, the envelope), plots and the per-step
export table."""
