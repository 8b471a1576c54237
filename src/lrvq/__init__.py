"""lrvq: trajectory forecasting with low-rank adapted VQ-VAE codebooks (LRVQ, ICPR 2024).

The public API (see docs/API.md)::

    import lrvq
    f = lrvq.load("sdd")                                        # -> Forecaster
    scenes = lrvq.load_dataset("sdd", "test").subset(range(10))  # -> SceneSet
    forecast = f.predict(scenes, k=20)                          # -> Forecast
    results = lrvq.evaluate(f, scenes)                          # -> Results
    several = lrvq.evaluate_selections(f, scenes)               # one draw, -> [Results] per selection
    forecast.plot(0, "scene.png")                               # or lrvq.plot(forecast, 0): a figure

The names are imported on first use, so ``import lrvq`` (and the ``lrvq`` command's start)
does not pay for torch until something needs it.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("lrvq")  # pyproject.toml's, for a wheel and an editable install alike
except PackageNotFoundError:  # the source folder on sys.path without an install
    __version__ = "0+unknown"
del PackageNotFoundError

_API = ("Forecast", "Forecaster", "Results", "evaluate", "evaluate_selections", "load", "load_dataset", "plot")
_CONFIG = "Config"  # lrvq.config.Config: the settings of a training run (configs/*.yaml)
__all__ = ["__version__", *_API, _CONFIG]


def __getattr__(name: str):
    if name in _API:
        from lrvq import api

        return getattr(api, name)
    if name == _CONFIG:
        from lrvq.config import Config

        return Config
    raise AttributeError(f"module 'lrvq' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_API) + [_CONFIG])
