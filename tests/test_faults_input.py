"""Bad input to the public API: each case is a bipedopt error naming the parameter, the value
and the fix, raised before any solve (the sweep's stand-in solver fails if it is called)."""

import dataclasses
import re
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import bipedopt
from bipedopt.exceptions import (
    BipedOptError,
    FrameNotFoundError,
    JointNotFoundError,
    ModelStructureError,
    ParameterError,
    URDFError,
)
from bipedopt.optimize.ipopt import FEASIBLE_IPOPT, WARM_IPOPT, check_ipopt_options
from bipedopt.optimize.solve import MAX_SPEED, SolveOptions, check_speed
from bipedopt.optimize.sweep import sweep_gaits, sweep_speeds
from bipedopt.robot.biped import Biped, BipedSpec, LegSpec


def never_solve(v, gait, **kwargs):
    """A sweep's solver that must not be reached: bad arguments are refused before."""
    raise AssertionError(f"the solver was called at v = {v}")


def with_spec(hydroid, **changes) -> Biped:
    return Biped.from_urdf_string(hydroid.urdf, dataclasses.replace(BipedSpec.hydroid(),
                                                                    **changes))


# -- IPOPT options ------------------------------------------------------------------------


def test_unknown_ipopt_option_is_named_at_construction():
    with pytest.raises(ParameterError, match=r"'no_such_option' is invalid: it must be a "
                       r"CasADi nlpsol option or an IPOPT option prefixed with 'ipopt\.'"):
        SolveOptions(ipopt={"no_such_option": 1})


@pytest.mark.parametrize(("key", "first"), [("ipopt.max_iterr", "ipopt.max_iter"),
                                            ("max_iter", "ipopt.max_iter"),
                                            ("ipopt.mu_stratgy", "ipopt.mu_strategy")])
def test_misspelt_ipopt_option_suggests_the_close_match_first(key, first):
    with pytest.raises(ParameterError, match=rf"{re.escape(repr(key))} is invalid.*"
                       rf"Did you mean {re.escape(repr(first))}"):
        SolveOptions(ipopt={key: 3})


def test_ipopt_value_of_the_wrong_type_names_the_option():
    with pytest.raises(ParameterError, match=r"SolveOptions\.ipopt\['ipopt\.max_iter'\] = "
                       r"'many' is invalid.*type mismatch"):
        SolveOptions(ipopt={"ipopt.max_iter": "many"})


def test_ipopt_setting_it_refuses_lists_the_valid_settings():
    """IPOPT prints the valid settings on the C stdout: they become part of the message."""
    with pytest.raises(ParameterError, match=r"'ipopt\.mu_strategy'\] = 'adaptiv' is invalid.*"
                       r"not a valid setting.*adaptive"):
        SolveOptions(ipopt={"ipopt.mu_strategy": "adaptiv"})


@pytest.mark.parametrize("bad", [[("ipopt.max_iter", 3)], "ipopt.max_iter=3", {3: "x"}])
def test_ipopt_options_must_be_a_dict_of_names(bad):
    with pytest.raises(ParameterError, match=r"SolveOptions\.ipopt"):
        SolveOptions(ipopt=bad)


def test_valid_ipopt_options_pass_unchanged():
    opts = {"ipopt.max_iter": 50, "print_time": True, **WARM_IPOPT, **FEASIBLE_IPOPT}
    assert SolveOptions(ipopt=opts).ipopt == opts
    assert check_ipopt_options({}) == {}


@pytest.mark.parametrize(("field", "value", "message"), [
    ("samples", 1, r"SolveOptions\.samples = 1 is invalid: it must be an integer >= 2"),
    ("verify_samples", 0, r"SolveOptions\.verify_samples = 0 .* integer >= 1"),
    ("refine_rounds", -1, r"SolveOptions\.refine_rounds = -1 .* integer >= 0"),
    ("refine_rounds", 2.5, r"SolveOptions\.refine_rounds = 2\.5 .* integer >= 0"),
    ("homotopy", ("x",), r"SolveOptions\.homotopy = \('x',\) .* limit scales > 0"),
    ("homotopy", (2.0, -1.0), r"SolveOptions\.homotopy = \(2\.0, -1\.0\) .* > 0"),
    ("problem", None, r"SolveOptions\.problem = None .* a ProblemOptions"),
])
def test_solve_options_fields(field, value, message):
    with pytest.raises(ParameterError, match=message):
        SolveOptions(**{field: value})


# -- speeds and starts --------------------------------------------------------------------


@pytest.mark.parametrize(("v", "message"), [
    (1e300, r"v = 1e\+300 is invalid: it must be finite and > 0 \[m/s\], at most 10 m/s"),
    (float("inf"), r"v = inf is invalid"), (float("nan"), r"v = nan is invalid"),
    (0.0, r"v = 0\.0 is invalid"), ("0.5", r"v = '0\.5' is invalid: it must be a walking speed"),
    (True, r"v = True is invalid"),
])
def test_speed_that_is_no_walking_speed(v, message):
    with pytest.raises(ParameterError, match=message):
        check_speed(v)


def test_optimize_gait_refuses_an_absurd_speed_before_building():
    with pytest.raises(ParameterError, match=rf"at most {MAX_SPEED:g} m/s"):
        bipedopt.optimize_gait(1e300)


def test_initial_guess_of_nans_is_refused_before_ipopt():
    from solutions import guess_solution

    x = np.full(guess_solution().x.size, np.nan)
    x[5:] = 0.0
    with pytest.raises(ParameterError, match=r"initial_guess = 'array with 5 NaN/inf entries "
                       r"\(the first at index 0: nan\)' is invalid: it must be finite"):
        bipedopt.optimize_gait(0.9, initial_guess=x, atlas=False)


def test_initial_guess_that_is_no_array():
    with pytest.raises(ParameterError, match=r"initial_guess = 'fast' is invalid: it must be a "
                       r"GaitSolution, a StartSpec, None or an array of \d+ numbers"):
        bipedopt.optimize_gait(0.9, initial_guess="fast", atlas=False)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"robot": "hydroid"}, r"robot = 'hydroid' is invalid: it must be a bipedopt\.Biped or None"),
    ({"options": "fast"}, r"options = 'fast' is invalid: it must be a SolveOptions or None"),
])
def test_robot_and_options_of_the_wrong_type(kwargs, message):
    from bipedopt.optimize.solve import solve_from

    for solve in (bipedopt.optimize_gait, solve_from):
        with pytest.raises(ParameterError, match=message):
            solve(0.9, **kwargs)


# -- sweeps -------------------------------------------------------------------------------


@pytest.mark.parametrize(("speeds", "message"), [
    (["fast"], r"speeds\[0\] = 'fast' is invalid: it must be a walking speed"),
    ([0.5, 1e300], r"speeds\[1\] = 1e\+300 is invalid: it must be finite and > 0 \[m/s\], "
                   r"at most 10"),
    ([0.5, -0.1], r"speeds\[1\] = -0\.1 is invalid"),
    ([0.5, float("nan")], r"speeds\[1\] = nan is invalid"),
    ("0.5", r"speeds = '0\.5' is invalid: it must be a list of speeds"),
    (0.5, r"speeds = 0\.5 is invalid: it must be a list of speeds"),
    ([], r"speeds = \[\] is invalid: it must be a non-empty list"),
])
def test_sweep_speeds_refuses_bad_speeds_before_solving(speeds, message):
    with pytest.raises(ParameterError, match=message):
        sweep_speeds("heel-toe", speeds, solver=never_solve, progress=False)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"chain_length": 0}, r"chain_length = 0 is invalid: it must be an integer >= 1"),
    ({"chain_length": 2.5}, r"chain_length = 2\.5 is invalid"),
    ({"jobs": -2}, r"jobs = -2 is invalid: it must be None or an integer >= 0"),
    ({"resolution": "x"}, r"resolution = 'x' is invalid: it must be None or a width >= 0"),
    ({"resolution": -0.01}, r"resolution = -0\.01 is invalid"),
    ({"executor": "pool"}, r"executor = 'pool' is invalid: it must be None or a "
                           r"concurrent\.futures\.Executor"),
    ({"seed_starts": 0}, r"seed_starts = 0 is invalid: it must be an integer in 1 \.\. 16"),
    ({"seed_starts": 17}, r"seed_starts = 17 is invalid"),
    ({"seed_starts": 2.0}, r"seed_starts = 2\.0 is invalid"),
    ({"seed_starts": True}, r"seed_starts = True is invalid"),
])
def test_sweep_speeds_refuses_bad_arguments_before_solving(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        sweep_speeds("heel-toe", [0.5], solver=never_solve, progress=False, **kwargs)


def test_sweep_gaits_wants_a_list_of_gaits():
    with pytest.raises(ParameterError, match=r"gaits = 'heel-toe' is invalid: it must be a "
                       r"list of gait names\. e\.g\. sweep_gaits\(\['heel-toe'\]\)"):
        sweep_gaits("heel-toe", [0.5], solver=never_solve, progress=False)


def test_sweep_gaits_checks_every_argument_before_the_pool_starts():
    with ThreadPoolExecutor(1) as pool, pytest.raises(ParameterError, match=r"speeds\[0\]"):
        sweep_gaits(["heel-toe", "flat-foot"], ["fast"], jobs=2, solver=never_solve,
                    executor=pool, progress=False)
    with pytest.raises(ParameterError, match=r"seed_starts = 17 is invalid"):
        sweep_gaits(["heel-toe", "flat-foot"], [0.5], jobs=2, solver=never_solve,
                    seed_starts=17, progress=False)


# -- robot specs --------------------------------------------------------------------------


@pytest.mark.parametrize(("what", "unit"), [("torque_limits", "N.m"),
                                            ("velocity_limits", "rad/s"),
                                            ("power_limits", "W")])
@pytest.mark.parametrize("value", ["50", -5.0, 0, float("nan"), None, True])
def test_limit_override_that_is_no_positive_number(what, unit, value):
    with pytest.raises(ParameterError, match=rf"BipedSpec\.{what}\['left_knee'\] = "
                       rf"{re.escape(repr(value))} is invalid: it must be a finite number > 0 "
                       rf"\[{re.escape(unit)}\]"):
        BipedSpec(**{what: {"left_knee": value}})


@pytest.mark.parametrize("what", ["torque_limits", "velocity_limits", "power_limits"])
def test_limit_overrides_must_be_a_dict_of_names(what):
    with pytest.raises(ParameterError, match=rf"BipedSpec\.{what} = \[1, 2\] is invalid"):
        BipedSpec(**{what: [1, 2]})
    with pytest.raises(ParameterError, match=rf"a key of BipedSpec\.{what} = 3 is invalid"):
        BipedSpec(**{what: {3: 1.0}})


@pytest.mark.parametrize(("what", "typo", "meant"), [
    ("torque_limits", "left_kne", "left_knee"), ("velocity_limits", "right_hipp", "right_hip"),
    ("power_limits", "left_ankel", "left_ankle"),
])
def test_misspelt_limit_override_is_an_error_naming_the_valid_joints(hydroid, what, typo,
                                                                     meant):
    """A limit of a joint that is not actuated would be ignored: the typo is an error."""
    changes = {what: {typo: 5.0}}
    if what == "power_limits":
        changes[what] = {**BipedSpec.hydroid().power_limits, typo: 5.0}
    with pytest.raises(JointNotFoundError, match=rf"joint '{typo}' is not in the model\. "
                       rf"Did you mean '{meant}'.*BipedSpec\.{what} takes the actuated joints "
                       r"\(valid joint names: left_hip, left_knee, left_ankle, right_hip, "
                       r"right_knee, right_ankle\)") as info:
        with_spec(hydroid, **changes)
    assert info.value.suggestions[0] == meant


def test_a_valid_override_still_applies(hydroid):
    b = with_spec(hydroid, torque_limits={"left_knee": 12})
    assert b.torque_limit[b.actuated_joint_names.index("left_knee")] == 12.0


def test_leg_joint_that_is_no_name():
    with pytest.raises(ParameterError, match=r"LegSpec\.hip = 3 is invalid: it must be the name "
                       r"of a joint or frame of the model \(a string\)"):
        LegSpec(3, "left_knee", "left_ankle", "left_heel", "left_toe", "left_sole")


@pytest.mark.parametrize(("base", "message"), [
    (("base_x", "base_z"), r"base = \('base_x', 'base_z'\) is invalid: it must be three joint "
                           r"names"),
    (("base_x", "base_z", 7), r"base = 7 is invalid: it must be the name"),
])
def test_base_joints_that_are_no_names(base, message):
    with pytest.raises(ParameterError, match=message):
        BipedSpec(base=base)


def test_misspelt_foot_frame_suggests_the_close_match(hydroid):
    spec = dataclasses.replace(BipedSpec.hydroid(), left=dataclasses.replace(
        LegSpec.named("left"), heel="left_heal"))
    with pytest.raises(FrameNotFoundError, match=r"frame 'left_heal' is not in the model\. "
                       r"Did you mean 'left_heel'"):
        Biped.from_urdf_string(hydroid.urdf, spec)


# -- robot models -------------------------------------------------------------------------


@pytest.mark.parametrize(("mass", "shown"), [("-29.0", "'-29.0'"), ("nan", "'nan'"),
                                             ("29,0", "'29,0'")])
def test_bad_link_mass_is_named_by_link(hydroid, tmp_path, mass, shown):
    """Not a singular mass matrix of the whole base subtree: the trunk's mass is wrong."""
    xml = hydroid.urdf.replace('<mass value="29.0"/>', f'<mass value="{mass}"/>', 1)
    assert xml != hydroid.urdf
    path = tmp_path / "robot.urdf"
    path.write_text(xml)
    for load in (lambda: Biped.from_urdf(path), lambda: Biped.from_urdf_string(xml)):
        with pytest.raises(ModelStructureError, match=rf"^link 'trunk' of .*: has mass "
                           rf"{re.escape(shown)}; a mass must be a finite number >= 0 \[kg\]"):
            load()


def test_negative_mass_in_a_model_is_named_by_link(hydroid):
    model = hydroid.model.copy()
    trunk = model.getJointId("base_pitch")
    inertia = model.inertias[trunk].copy()
    inertia.mass = -29.0
    model.inertias[trunk] = inertia
    with pytest.raises(ModelStructureError, match=r"^link 'trunk': has mass -29 kg; a mass "
                       r"must be finite and >= 0"):
        Biped(model, BipedSpec.hydroid())


def test_negative_link_inertia_is_named_by_link(hydroid):
    m = re.search(r'<link name="left_thigh">.*?iyy="([^"]+)"', hydroid.urdf, re.S)
    xml = hydroid.urdf[:m.start(1)] + "-" + hydroid.urdf[m.start(1):]
    with pytest.raises(ModelStructureError, match=r"^link 'left_thigh': has a rotational "
                       r"inertia with principal moments \[-0\.07"):
        Biped.from_urdf_string(xml)


def test_urdf_of_random_bytes_is_a_urdf_error(tmp_path):
    path = tmp_path / "robot.urdf"
    path.write_bytes(np.random.default_rng(0).bytes(2000))
    with pytest.raises(URDFError, match=r"robot\.urdf': not a text file: byte 0x[0-9a-f]{2} "
                       r"at offset \d+ is not UTF-8, and URDF is XML text") as info:
        Biped.from_urdf(path)
    assert isinstance(info.value.__cause__, UnicodeDecodeError)


@pytest.mark.parametrize(("make", "message"), [
    (lambda p: p.mkdir(), r"not a file \(a folder\?\)"),
    (lambda p: None, r"no such file"),
    (lambda p: p.write_text(""), r"does not contain a valid URDF model"),
])
def test_urdf_path_that_is_no_urdf(tmp_path, make, message):
    path = tmp_path / "robot.urdf"
    make(path)
    with pytest.raises(URDFError, match=message):
        Biped.from_urdf(path)


def test_sagittal_reduction_reads_its_urdf_the_same_way(tmp_path):
    from bipedopt.robot.sagittal import sagittal

    path = tmp_path / "robot.urdf"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(URDFError, match=r"not a text file: byte 0xff at offset 0"):
        sagittal(path, keep=["a"])


def test_every_error_here_is_a_bipedopt_error():
    """Parameter errors stay ValueErrors (``except ValueError`` keeps working)."""
    assert issubclass(ParameterError, ValueError) and issubclass(ParameterError, BipedOptError)
    with pytest.raises(ValueError):
        SolveOptions(ipopt={"ipopt.max_iter": "many"})


# -- the meshcat player ---------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"host": 3}, r"host = 3 is invalid: it must be an address or host name"),
    ({"host": ""}, r"host = '' is invalid"),
    ({"port": 0}, r"port = 0 is invalid: it must be None .* or a port number in 1\.\.65535"),
    ({"port": "7000"}, r"port = '7000' is invalid"),
])
def test_player_host_and_port_are_checked_before_a_server_starts(hydroid, kwargs, message):
    from bipedopt.viz import MeshcatPlayer

    with pytest.raises(ParameterError, match=message):
        MeshcatPlayer(hydroid, **kwargs)



# -- atlas ---------------------------------------------------------------------------------


def test_an_atlas_of_another_robot_is_refused_before_any_solve():
    """An atlas passed for a robot it is not of would start nothing: the solve would run
    cold from the built-in guess without a word. The shipped atlas, passed explicitly,
    starts the Hydroid's solve as by default."""
    from bipedopt.gait.catalog import get_gait
    from bipedopt.optimize.atlas import Atlas
    from bipedopt.optimize.strategy import atlas_starts

    with pytest.raises(ParameterError, match=r"atlas = 'an atlas of robot 0123456789abcdef' "
                                             r"is invalid: it must be an atlas of the robot "
                                             r"solved for \([0-9a-f]{16}\)\. Build one"):
        bipedopt.optimize_gait(0.5, "heel-toe", atlas=Atlas("0123456789abcdef"))
    shipped = Atlas.builtin()
    gait = get_gait("heel-toe")
    near = atlas_starts(0.5, gait, None, None, "qp", None, None, shipped)
    assert [s.speed for s in near] == [0.5]
    assert near == atlas_starts(0.5, gait, None, None, "qp", None, None, None)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"gait": "flat-foot"}, r"atlas = 'an atlas of the gaits: heel-toe' is invalid: it must "
                            r"be an atlas holding flat-foot gaits\. Build one"),
    ({"knots": (4, 3)}, r"atlas = \"an atlas of heel-toe gaits with Knots\(ss=3, ds=3\), "
                        r"distribution 'qp'\" is invalid: it must be an atlas of heel-toe "
                        r"gaits with Knots\(ss=4, ds=3\), distribution 'qp'"),
    ({"distribution": "paper"}, r"must be an atlas of heel-toe gaits with Knots\(ss=3, "
                                r"ds=3\), distribution 'paper' \(the problem solved\)"),
    ({"options": "absolute speeds"}, r"atlas = 'an atlas with SolveOptions\(problem=\.\.\.\) "
                                     r"other than the default transcription' is invalid"),
])
def test_an_atlas_that_fits_no_solve_of_the_problem_is_refused(kwargs, message):
    """An atlas passed explicitly whose entries cannot start the solve asked for (another
    gait, knots, distribution or transcription) would leave it cold without a word. The
    shipped atlas (atlas=None) still starts nothing there, silently: it is the default."""
    from bipedopt.gait.catalog import get_gait
    from bipedopt.gait.transcription import ProblemOptions
    from bipedopt.optimize.atlas import Atlas
    from bipedopt.optimize.solve import SolveOptions
    from bipedopt.optimize.strategy import atlas_starts

    shipped = Atlas.builtin()
    heel_toe_only = Atlas(shipped.robot, {"heel-toe": shipped.entries["heel-toe"]})
    if kwargs.get("options"):
        kwargs = {**kwargs, "options": SolveOptions(
            problem=ProblemOptions(limited_speeds="absolute"))}
    call = {"gait": "heel-toe", **kwargs}
    with pytest.raises(ParameterError, match=message):
        bipedopt.optimize_gait(0.5, **call, atlas=heel_toe_only)
    gait = get_gait(call["gait"])
    args = (call.get("knots"), call.get("distribution", "qp"), call.get("options"), None)
    if "gait" not in kwargs:  # (the shipped atlas holds both gaits)
        assert atlas_starts(0.5, gait, None, *args, None) == []


# -- errors across processes ----------------------------------------------------------------

ONE_OF_EACH = {
    "BipedOptError": lambda E: E("plain message"),
    "URDFError": lambda E: E("robot.urdf", "no <robot> element"),
    "NameNotFoundError": lambda E: E("joint", "kneee", ["knee", "hip"]),
    "JointNotFoundError": lambda E: E("kneee", ["knee", "hip"], "see robot.joint_names"),
    "FrameNotFoundError": lambda E: E("heell", ["heel", "toe"]),
    "DimensionError": lambda E: E("q", 9, (8,), "q has nq entries"),
    "ParameterError": lambda E: E("speed", -1.0, "in (0, 10] m/s", "walk forward"),
    "ChoiceError": lambda E: E("gait", "heel-too", ["heel-toe", "flat-foot"]),
    "ModelStructureError": lambda E: E("left leg", "not planar"),
    "LegChainError": lambda E: E("left", "knee", "rotates about x"),
    "MissingLimitError": lambda E: E("knee", "torque", None),
    "SingularMassMatrixError": lambda E: E("ankle", ["foot"], 0.0),
    "SolutionFileError": lambda E: E("sol.npz", "truncated", "solve again"),
}


def _error_classes() -> dict[str, type]:
    import inspect

    import bipedopt.exceptions as exceptions

    return {name: cls for name, cls in inspect.getmembers(exceptions, inspect.isclass)
            if issubclass(cls, BipedOptError) and cls.__module__ == exceptions.__name__}


def test_every_error_pickles_with_its_message_and_fields():
    """A pickled error comes back of its class, with its message and every field: the
    constructors' arguments differ from the message ``Exception`` keeps, so the default
    unpickling (the class called with the message) failed."""
    import pickle

    classes = _error_classes()
    assert set(classes) == set(ONE_OF_EACH)  # (a new error class needs its example here)
    for name, cls in classes.items():
        err = ONE_OF_EACH[name](cls)
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is cls and str(back) == str(err) and back.args == err.args
        assert vars(back) == vars(err)


def _raise_parameter_error():
    raise ParameterError("starts", 0, "an int in 1 .. 16")


def test_an_error_raised_in_a_worker_process_reaches_the_caller_as_itself():
    """A worker's ParameterError is raised in the caller as such (it broke the pool:
    ``BrokenProcessPool``, the message lost)."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1) as pool:
        future = pool.submit(_raise_parameter_error)
        with pytest.raises(ParameterError, match=r"starts = 0 is invalid") as caught:
            future.result(timeout=60)
        assert caught.value.name == "starts" and caught.value.value == 0
        assert pool.submit(int, "7").result(timeout=60) == 7  # (the pool still works)
