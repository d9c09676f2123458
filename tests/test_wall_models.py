"""The wall models' registry (solver/wall_models.py): a model is its class there and its name in schema.WALL_MODELS."""
import pytest


def test_a_wall_model_class_without_its_name_in_the_schema_is_refused():
    """A WallModel class registers by its name in schema.WALL_MODELS; one without it (or a name without a
    class) stops wall_models from building MODELS, instead of running with a model no configuration reaches."""
    import gc
    from solver import schema, wall_models

    class Stray(wall_models.WallModel):
        name = "stray"

    with pytest.raises(RuntimeError, match="stray"):
        wall_models._models()
    del Stray
    gc.collect()
    assert tuple(wall_models._models()) == schema.WALL_MODELS


def test_every_wall_model_a_configuration_accepts_has_a_class():
    """schema.WALL_MODELS (the names scene.walls accepts) and wall_models.MODELS (their classes) list the same
    models in the same order: a model's index is its compile-time code in both."""
    from solver import schema, wall_models
    assert tuple(wall_models.MODELS) == schema.WALL_MODELS
    for name, cls in wall_models.MODELS.items():
        assert cls.name == name and wall_models.code(name) == schema.WALL_MODELS.index(name)
        assert set(cls.sums) <= {"pressure", "continuity"}
        assert cls.fresh_start is None or cls.fresh_start in wall_models.MODELS


def test_only_summation_walls_have_the_contact_potential():
    """The faces' contact potential (physics.md 3.6) is compiled in for the models that declare it: summation
    walls only (tests/test_walls.py checks its force and that a Simulation without it has contact_k = 0)."""
    from solver import wall_models
    assert [name for name, cls in wall_models.MODELS.items() if cls.contact] == ["summation"]
