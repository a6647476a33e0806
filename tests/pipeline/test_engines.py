"""The engine registry: every engine behind one interface, unknown names refused by name."""

import pytest

from icemap.errors import InputError
from icemap.pipeline.engines import ENGINES, get_engine
from icemap.pipeline.options import AnalyzeOptions


def test_unknown_engine_names_the_valid_ones():
    with pytest.raises(InputError, match="engine 'spark' is unknown: choose one of local, dask"):
        get_engine("spark")


def test_every_engine_is_made_from_the_options():
    for name in ENGINES:
        if name == "dask":
            pytest.importorskip("distributed")
        engine = get_engine(name).from_options(AnalyzeOptions(workers=3, scheduler=None))
        assert engine.workers == 3 and callable(engine.run)


def test_local_engine_runs_no_task_without_starting_processes():
    seen = []
    get_engine("local").from_options(AnalyzeOptions(workers=2)).run([], seen.append, seen.append)
    assert seen == []
