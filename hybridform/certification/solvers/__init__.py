"""The certifier's numerical engines: ``_programs`` (every LP and SDP, formulated once in
cvxpy and solved by Clarabel: the gain LPs, the LMIs and the SOS identities; statuses mapped
to our own; ``_conic`` re-exports its vocabulary), ``_interval`` (interval branch-and-bound
with outward rounding), ``_sos`` (the float-checked Putinar bound of one edge) and
``_sos_search`` (the joint SOS gain search)."""
