"""The Engine protocol, one shared test over both engines: results in order, progress per task, errors out."""
import operator

import pytest

from pipelines.engines import DaskEngine, Engine, LocalEngine, make_engine


def _fail(x):
    if x == 3:
        raise ValueError("task 3 failed")
    return x


@pytest.fixture(scope="module", params=["local", "dask"])
def engine(request):
    made = make_engine(request.param, workers=2)
    yield made
    made.close()


def test_an_engine_keeps_the_protocol(engine):
    assert isinstance(engine, Engine) and engine.name in ("local", "dask")


def test_results_come_in_the_order_of_the_arguments(engine):
    ticks = []
    out = engine.map(operator.mul, list(range(12)), [10] * 12, progress=ticks.append)
    assert out == [10 * i for i in range(12)]
    assert ticks == [1] * 12


def test_no_arguments_no_tasks(engine):
    assert engine.map(operator.neg, []) == []


def test_a_failing_task_fails_the_map_with_its_error(engine):
    with pytest.raises(ValueError, match="task 3 failed"):
        engine.map(_fail, list(range(6)))


def test_engines_by_name():
    assert isinstance(make_engine("local"), LocalEngine)
    with pytest.raises(ValueError, match="unknown engine"):
        make_engine("spark")
    assert DaskEngine.name == "dask"
