"""The names of the QP's outflow bounds and their words, in a module that imports nothing: the
run parameters of a static run read them without loading the optimization stack."""

#: The MPC outflow bounds: the piecewise-linear orifice curve, or the paper's beta V (eq. 19).
OUTFLOW_LIMITS = ("linear", "orifice")
#: The dashboard's words for each outflow bound (tests/backend/test_vocabularies.py keeps the keys
#: equal to OUTFLOW_LIMITS).
OUTFLOW_LIMIT_LABELS: dict[str, str] = {
    "linear": "linear (the paper's beta V)",
    "orifice": "orifice curve",
}
