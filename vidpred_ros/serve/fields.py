"""A request's fields as numbers, or an InputError that names the field and the value."""

from __future__ import annotations

import numpy as np

from vidpred_ros.errors import InputError


def numbers(name: str, values, ndim: int | None = None, dtype=np.float64) -> np.ndarray:
    """``values`` as a ``dtype`` array, or InputError naming ``name`` (strings, objects and ragged lists refused;
    every value finite, also once in ``dtype``)."""
    try:
        array = np.asarray(values)
    except (TypeError, ValueError) as error:
        raise InputError(f"{name} is not an array of numbers: {error}") from None
    if array.dtype == bool or not (np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)):
        raise InputError(f"{name} must hold numbers, got {array.dtype} values")
    if ndim is not None and array.ndim != ndim:
        raise InputError(f"{name} must have {ndim} dimension(s), got shape {array.shape}")
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported below, naming the value
        original, array = array, array.astype(dtype, copy=False)
    finite = np.isfinite(array)
    if not finite.all():
        bad = int(np.flatnonzero(~finite.reshape(-1))[0])
        value = original.reshape(-1)[bad]
        why = f" (it overflows {np.dtype(dtype).name})" if np.isfinite(value) else ""
        raise InputError(f"{name}[{bad}] is {value}{why}: every value must be finite")
    return array


def check_range(name: str, values: np.ndarray, mean: tuple[float, ...], std: tuple[float, ...],
                names: tuple[str, ...], deviations: float) -> None:
    """InputError for the first value (last axis: the vector) farther than ``deviations`` standard deviations
    from the training data's mean, naming the index, the component and the accepted range."""
    mean_, std_ = np.asarray(mean, np.float64), np.asarray(std, np.float64)
    far = np.abs((values - mean_) / std_) > deviations
    if far.any():
        index = np.unravel_index(int(np.flatnonzero(far)[0]), values.shape)
        column = index[-1]
        what = f" ({names[column]})" if names else ""
        low, high = mean_[column] - deviations * std_[column], mean_[column] + deviations * std_[column]
        raise InputError(f"{name}{list(map(int, index))}{what} = {float(values[index]):.6g} is far outside what the "
                         f"model was trained on: {abs(float(values[index]) - mean_[column]) / std_[column]:.3g} "
                         f"standard "
                         f"deviations from the mean {mean_[column]:.4g}; accepted {low:.4g} to {high:.4g} "
                         f"(max_input_deviation={deviations:g})")


def integer(name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name} must be an integer, got {type(value).__name__} {value!r:.40}")
    if not low <= int(value) <= high:
        raise InputError(f"{name} must be in [{low}, {high}], got {value}")
    return int(value)


def flag(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be true or false, got {type(value).__name__} {value!r:.40}")
    return bool(value)
