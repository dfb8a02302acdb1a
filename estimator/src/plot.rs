//! PNG figures (placeholder until the plotting lands).
