"""belt-monitor: condition monitoring of steel-cord rubber conveyor belts.

The physics (docs/physics.md): Kelvin cords in parallel with a standard-linear-solid rubber
matrix, identified window by window from a first-order Fourier fit of force and displacement;
the drift of the whole belt's stiffness and damping against its baseline points to cord
degumming. The subpackages follow the flow of the data:

- :mod:`monitor.physics` - belt model, simulator, Fourier fit, inversion, joint fit, laws;
- :mod:`monitor.iotools` - file formats at the edge (MCAP recordings, CSV, TOML, atomic files);
- :mod:`monitor.identification` - windows of whole periods, quality gates, identification;
- :mod:`monitor.detection` - observables, baselines, drift, isolation, causes, alerts;
- :mod:`monitor.discovery` - what the model lacks, found on held-out data;
- :mod:`monitor.datasets` - synthetic recordings and cases with their truth;
- :mod:`monitor.reports` - figures and self-contained HTML reports;
- :mod:`monitor.store` - the results store of scheduled jobs.

The names a notebook needs are here::

    import monitor as bm

    reader = bm.read_recordings("log.mcap")                 # one or several MCAP files
    frames = bm.identify_frames(reader)                     # windows and rejects, as DataFrames
    baselines = bm.read_baselines("baseline.json")          # the belts' own (belt-monitor baseline fit)
    result = bm.Detector(baselines).process(frames.windows, frames.rejects)
    b1 = result.bins[result.bins.belt_id == "b1"]           # hourly evidence of one belt
    bm.change_figure(b1, [a for a in result.alerts if a.belt_id == "b1"])

    found = bm.Discovery().fit(bm.load_input("sweep.csv"))  # effects the model lacks
    model = bm.read_model("out/model.json")                 # a discovered model, saved by discover
    model.predict_moduli([0.1, 1.0], [20.0, 40.0])          # storage and loss moduli of the sweep
"""
from importlib import import_module

__version__ = "0.1.0"

#: The notebook names, each imported from its module when first used (``import monitor`` stays
#: cheap: the command line and every subpackage import it).
_NAMES = {
    "read_recordings": "monitor.iotools.recording",
    "load_time_series": "monitor.iotools.recording",
    "identify_frames": "monitor.identification.stream",
    "StreamIdentifier": "monitor.identification.stream",
    "WindowSettings": "monitor.identification.settings",
    "Detector": "monitor.detection",
    "DetectionParameters": "monitor.detection",
    "PaperBaseline": "monitor.detection",
    "fit_baseline": "monitor.detection",
    "SelfCommissioning": "monitor.detection",
    "belt_verdict": "monitor.detection",
    "read_baselines": "monitor.iotools.detection_files",
    "write_baselines": "monitor.iotools.detection_files",
    "change_figure": "monitor.reports.condition",
    "values_figure": "monitor.reports.condition",
    "risk_figure": "monitor.reports.condition",
    "quality_figure": "monitor.reports.condition",
    "BeltDescription": "monitor.physics.description",
    "Belt": "monitor.physics.model",
    "BeltGeometry": "monitor.physics.model",
    "KelvinCords": "monitor.physics.model",
    "StandardLinearSolid": "monitor.physics.model",
    "simulate_force": "monitor.physics.simulate",
    "Discovery": "monitor.discovery",
    "DiscoveredModel": "monitor.discovery",
    "load_input": "monitor.iotools.discovery",
    "read_model": "monitor.iotools.discovery",
    "write_model": "monitor.iotools.discovery",
}

__all__ = [*_NAMES, "__version__"]


def __getattr__(name: str):
    if name in _NAMES:
        value = getattr(import_module(_NAMES[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'monitor' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_NAMES))
