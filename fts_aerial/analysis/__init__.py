"""Analysis of runs: metrics tables (paper Table II style) and figures (Figs. 4-5 style)."""
