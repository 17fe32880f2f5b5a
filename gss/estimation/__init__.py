"""State estimation and the 113 system variables (Table 2, docs/design.md#system-variables).

`Estimator` turns sensor readings and the platform state into the vector x whose layout
`system_variables` defines once for the stabilizer, the recordings and the datasets.
The filters load lazily, so the schema can name the variables without importing pinocchio.
"""

from importlib import import_module

from gss.estimation.system_variables import (
    CATEGORIES,
    GROUPS,
    N_VARIABLES,
    UNITS,
    VARIABLE_NAMES,
    VARIABLES,
    Variable,
    describe,
    index,
    indices,
)

__all__ = [
    "CATEGORIES",
    "GROUPS",
    "N_VARIABLES",
    "UNITS",
    "VARIABLES",
    "VARIABLE_NAMES",
    "AttitudeFilter",
    "Differentiator",
    "Estimator",
    "EstimatorConfig",
    "LipmFilter",
    "Variable",
    "describe",
    "index",
    "indices",
]

_LAZY = {
    "AttitudeFilter": "gss.estimation.attitude",
    "LipmFilter": "gss.estimation.com_filter",
    "Differentiator": "gss.estimation.differentiator",
    "Estimator": "gss.estimation.estimator",
    "EstimatorConfig": "gss.estimation.estimator",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
