"""State estimation and the 113 system variables (Table 2, DESIGN §7).

`Estimator` turns sensor readings and the platform state into the vector x whose layout
`system_variables` defines once for the stabilizer, the recordings and the datasets.
"""

from gss.estimation.attitude import AttitudeFilter
from gss.estimation.com_filter import LipmFilter
from gss.estimation.differentiator import Differentiator
from gss.estimation.estimator import Estimator, EstimatorConfig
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
