"""MAVSDK's params example (MAVSDK repo py/aiomavsdk/examples/params.py, the 4.x port of
cpp/examples/params; MAVSDK-Python's all_params.py is its get_all) run as an acceptance
program: ``get_all``, then ``get`` and ``set`` on two int and two float parameters, each
read back and restored.

The parameters: COM_OF_LOSS_T (float) and COM_OBL_RC_ACT (int), which offboard programs
tune, and MIS_TAKEOFF_ALT (float, MAVSDK's action.get/set_takeoff_altitude) and
SYS_FAILURE_EN (int, failure injection), which PX4 has and MAVSDK programs use.
The example's get_param/set_param logic is kept (float first, int on WRONG_TYPE; a value
that parses as int is set as int); PORTING marks the changes. Its "Failed" printouts
become failures here; all parameters are tried, the result names the first that failed.
"""

from __future__ import annotations

import argparse
from typing import Any

from mavsdk.asyncio.plugins.param import ParamAsync

from tests.clients.common import Progress, Stop, connect, main_async, mavsdk_error

# (name, value to set, as the example's command line would give it)
PARAMS = (
    ("COM_OF_LOSS_T", "1.5"),
    ("COM_OBL_RC_ACT", "4"),
    ("MIS_TAKEOFF_ALT", "3.5"),
    ("SYS_FAILURE_EN", "1"),
)


async def get_all(param: ParamAsync, print_: Progress) -> dict[str, Any]:
    all_params = await param.get_all_params()

    print("Int params:")
    for p in all_params.int_params:
        print(f"{p.name}: {p.value}")

    print("Float params:")
    for p in all_params.float_params:
        print(f"{p.name}: {p.value}")
    # Acceptance bookkeeping (not in the example): what the list held.
    return {p.name: p.value for p in [*all_params.int_params, *all_params.float_params]}


async def get_param(param: ParamAsync, name: str) -> float | int:
    print("Try as float param...", end="")
    try:
        float_value = await param.get_param_float(name)
        print("Ok")
        print(f"{name}: {float_value}")
        return float(float_value)
    except Exception as e:
        if "WRONG_TYPE" not in str(e):
            print(f"Failed: {e}")
            raise Stop(mavsdk_error(e)) from None  # PORTING: was return
        print("Wrong type")

    print("Try as int param next...", end="")
    try:
        int_value = await param.get_param_int(name)
        print("Ok")
        print(f"{name}: {int_value}")
        return int(int_value)
    except Exception as e:
        if "WRONG_TYPE" not in str(e):
            print(f"Failed: {e}")
            raise Stop(mavsdk_error(e)) from None  # PORTING: was return
        print("Failed")

    raise Stop(f"{name}: neither int nor float")  # PORTING: was a printout


async def set_param(param: ParamAsync, name: str, value: str) -> None:
    try:
        int_value = int(value)
        print(f"Setting {value} as integer...", end="")
        try:
            await param.set_param_int(name, int_value)
            print("Ok")
            return
        except Exception as e:
            if "WRONG_TYPE" not in str(e):
                print(f"Failed: {e}")
                raise Stop(mavsdk_error(e)) from None  # PORTING
    except ValueError:
        pass

    try:
        float_value = float(value)
        print(f"Setting {value} as float...", end="")
        try:
            await param.set_param_float(name, float_value)
            print("Ok")
            return
        except Exception as e:
            print(f"Failed: {e}")
            raise Stop(mavsdk_error(e)) from None  # PORTING
    except ValueError:
        pass

    raise Stop(f"{name}: neither int nor float")  # PORTING: was a printout


async def run(args: argparse.Namespace, print_: Progress) -> str:
    print_("Waiting to discover system...")
    # PORTING: the example's on_new_system / has_autopilot / is_connected loop is what
    # common.connect does (first_autopilot, then is_connected).
    _mavsdk, drone = await connect(args.url, print_)
    print_("Discovered autopilot")
    param = ParamAsync(drone)

    print_("get_all")
    listed = await get_all(param, print_)
    print(f"{len(listed)} parameters")

    failures: list[tuple[str, str]] = []
    done: list[str] = []
    for name, value in PARAMS:
        step = f"get/set {name}"
        print_(step)
        try:
            old = await get_param(param, name)
            await set_param(param, name, value)
            back = await get_param(param, name)  # acceptance: the set took
            if abs(float(back) - float(value)) > 1e-6:
                raise Stop(f"{name} read back {back} after setting {value}")
            await set_param(param, name, str(old))  # acceptance: leave it as it was
            done.append(f"{name} {old}->{value}")
        except Stop as exc:
            listed_or_not = "listed" if name in listed else "not in get_all_params()"
            failures.append((step, f"{exc} ({listed_or_not})"))
            continue
        if name not in listed:
            failures.append((step, f"{name} is not in get_all_params()"))
    if failures:
        rest = "; ".join(f"{s}: {w}" for s, w in failures[1:])
        raise Stop(failures[0][1] + (f"; also {rest}" if rest else ""), failures[0][0])
    return f"{len(listed)} parameters; " + ", ".join(done)


if __name__ == "__main__":
    main_async(run, __doc__, timeout_s=60.0)
