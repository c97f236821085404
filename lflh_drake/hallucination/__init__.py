"""Learning hallucination: g_psi, its losses, training and evaluation (LfLH Sec. III-B)."""
