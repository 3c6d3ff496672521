"""The certifier's numerical engines: ``_conic`` (the only place Clarabel is called: LPs and
sparse LMIs, statuses mapped to our own), ``_interval`` (interval branch-and-bound with
outward rounding) and ``_sos`` (Putinar certificates in cvxpy + Clarabel)."""
