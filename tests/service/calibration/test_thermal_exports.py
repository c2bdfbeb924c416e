"""The thermal model's C header: compiled, it evaluates every parameter as the model does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.service.calibration.test_exports import compile_and_run
from turncal.service.calibration.thermal_exports import PARAMETERS, thermal_c_header
from turncal.service.calibration.thermal_model import ThermalFit, ThermalModelError, fit_thermal

SET_POINTS = np.array([-40.0, -10.0, 25.0, 55.0, 85.0])
AT = [-60.0, -40.0, 3.5, 25.0, 71.25, 85.0, 120.0]  # beyond the range: clamped

PRINTER = """\
#include <stdio.h>
#include "calibration.h"
int main(void) {
    const float at[] = {%s};
    for (int p = 0; p < TURNCAL_THERMAL_PARAMETERS; p++) {
        for (unsigned k = 0; k < sizeof at / sizeof at[0]; k++)
            printf("%%.9e ", (double)turncal_thermal_value(p, at[k]));
        printf("\\n");
    }
    printf("%%d %%d\\n", TURNCAL_THERMAL_ACCEL_B_X, TURNCAL_THERMAL_GYRO_K_ZZ);
    return 0;
}
"""


def fits() -> dict[str, ThermalFit]:
    """A model of every parameter: biases near 0, K diagonal near 1, orders 1 to 3."""
    rng = np.random.default_rng(8)
    models = {}
    for index, name in enumerate(PARAMETERS):
        base = 1.0 if name.endswith(("xx", "yy", "zz")) else 1e-3
        coefficients = [base, 2e-5, -3e-7, 4e-9][: 2 + index % 3]
        values = np.polynomial.polynomial.polyval(SET_POINTS - 25.0, coefficients)
        sigma = 1e-7
        noisy = values + sigma * rng.standard_normal(len(SET_POINTS))
        models[name] = fit_thermal(SET_POINTS, noisy, np.full(len(SET_POINTS), sigma))
    return models


def test_the_header_compiles_and_evaluates_the_model_clamped_to_its_range(
    tmp_path: Path,
) -> None:
    models = fits()
    header = thermal_c_header("0388A1F2", models, {"part": "SIM-IMU"})
    source = PRINTER % ", ".join(f"{t}f" for t in AT)
    lines = compile_and_run(tmp_path, header, source).splitlines()
    assert lines[-1] == "0 23"
    clamped = np.clip(AT, SET_POINTS.min(), SET_POINTS.max())
    for name, line in zip(PARAMETERS, lines[:-1], strict=True):
        printed = np.array(line.split(), dtype=float)
        expected, _ = models[name].value(clamped)
        np.testing.assert_allclose(printed, expected, rtol=2e-6, atol=1e-9, err_msg=name)
    assert "accel.K.xy, order" in header and "SIM-IMU" in header


def test_a_model_missing_a_parameter_is_refused() -> None:
    models = fits()
    del models["gyro.b.y"]
    with pytest.raises(ThermalModelError, match=r"lacks gyro\.b\.y"):
        thermal_c_header("S1", models, {})
