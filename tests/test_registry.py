import pytest

from pipeline.registry import Registry, UnknownNameError


def test_register_get_and_names():
    reg: Registry[int] = Registry("thing")
    reg.add("a", 1)

    @reg.register("b")
    def b():
        return 2

    assert reg.get("a") == 1 and reg.get("b") is b
    assert reg.names() == ("a", "b") and "a" in reg and len(reg) == 2


def test_miss_lists_known_names():
    reg: Registry[int] = Registry("thing")
    reg.add("alpha", 1)
    with pytest.raises(UnknownNameError, match="unknown thing 'beta'; known: alpha"):
        reg.get("beta")


def test_double_registration_refused():
    reg: Registry[int] = Registry("thing")
    reg.add("a", 1)
    with pytest.raises(ValueError, match="already registered"):
        reg.add("a", 2)
