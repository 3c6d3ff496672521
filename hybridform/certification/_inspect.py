"""A certificate's claim looked at from outside the certifier: at other gains, and as a linear system.

Contract: :func:`gain_claim` gives the claim of a certificate with a ``gain_set`` as a function of
the gains (the formulas that decide the set; what a report's slices shade), :func:`linearisation`
the ``control.StateSpace`` a ``local`` certificate is about (what a report's pole map draws). Both
read a :class:`~hybridform.certification.Certificate` or its file form and build the same context
the certifier builds; neither calls a solver.
"""

from __future__ import annotations

import numpy as np

from hybridform.certification import _gain_set
from hybridform.certification._certificate import Level
from hybridform.certification._certifier import _context
from hybridform.certification.levels import _local
from hybridform.errors import CertificationError

__all__ = ["gain_claim", "linearisation"]


def gain_claim(model, certificate) -> _gain_set.GainClaim:
    """The claim of a certificate with a ``gain_set`` as a function of the gains (:class:`~hybridform.certification._gain_set.GainClaim`).

    ``certificate`` is a :class:`Certificate` or its file form (a dict, as ``to_json`` writes it).
    Raises :class:`~hybridform.errors.CertificationError` when it has no set or names a formation
    the model does not have."""
    data = certificate.to_json() if hasattr(certificate, "to_json") else certificate
    gs = data.get("gain_set") if isinstance(data, dict) else None
    if not isinstance(gs, dict) or gs.get("kind") not in ("box", "face_box", "polyhedron"):
        raise CertificationError("certificate: gain_set: the certificate has no gain set; fix: certify with "
                                 "gain_set=True (`hybridform certify --gain-set`)")
    gains = [(int(g["robot"]) - 1, int(g["neighbor"]) - 1, float(g["gamma"])) for g in data["gains"]]
    ctx, lev = _context(model, data["formation"], data["level"], gains, 0)
    gvec, _ = ctx.graph.gain_vector(gains)
    x = None
    if lev is Level.POINTWISE:
        conf = data["configuration"]
        x = np.asarray(conf["positions"] if isinstance(conf, dict) else conf, dtype=float)
    return _gain_set.GainClaim(ctx, lev, gs["kind"], gvec, x)


def linearisation(model, certificate) -> _local.Linearisation:
    """The linearisation a ``local`` certificate (a :class:`Certificate` or its file form) is about:
    the flow at the formation's target with the certificate's gains, as the local level builds it."""
    data = certificate.to_json() if hasattr(certificate, "to_json") else certificate
    if not isinstance(data, dict) or data.get("level") != Level.LOCAL.value:
        raise CertificationError("certificate: level: the linearisation is the local level's; fix: pass a certificate "
                                 "from `hybridform certify --level local`")
    gains = [(int(g["robot"]) - 1, int(g["neighbor"]) - 1, float(g["gamma"])) for g in data["gains"]]
    ctx, _ = _context(model, data["formation"], Level.LOCAL, gains, 0)
    gvec, _ = ctx.graph.gain_vector(gains)
    xs = _local._target(ctx)
    _, _, sysm, poles = _local._state_space(ctx, gvec, xs, _local._quotient(xs))
    return _local.Linearisation(sysm, poles, xs)
