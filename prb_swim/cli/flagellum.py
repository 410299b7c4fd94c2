"""``prb-swim flagellum ...``, ``fit drag-lift``, ``fit speeds``, ``reproduce table-iv`` (000/001)."""
from __future__ import annotations

from prb_swim.systems.flagellum import drag_lift, merry_go_round, module, vehicle


def register(sub, parents) -> None:
    fsub, rsub = parents["fit"], parents["reproduce"]
    fdl = fsub.add_parser("drag-lift", help="flagellum C_D and C_L from tracked marker positions in the static test")
    drag_lift.add_drag_lift_arguments(fdl)          # adds its own --set
    fdl.set_defaults(func=drag_lift.run_cli)
    fs = fsub.add_parser(
        "speeds", help="merry-go-round rig unknowns or filament C_D, C_L from measured arm speeds (001 Table IV)")
    merry_go_round.add_fit_speeds_arguments(fs)
    fs.set_defaults(func=merry_go_round.run_fit_speeds_cli)
    fl = sub.add_parser("flagellum", help="the soft flagellum propeller of 000/001: rigs and studies")
    fl.set_defaults(_group_parser=fl)
    flsub = fl.add_subparsers(dest="flagellum_command", metavar="WHAT")
    module.add_arguments(flsub)
    for name, p in flsub.choices.items():
        p.set_defaults(func=module.run_cli)
    v = flsub.add_parser("vehicle", help="the four-flagella vehicle of 001 Sec. VI: straight, steer or hold")
    vehicle.add_vehicle_arguments(v)
    v.set_defaults(func=vehicle.run_vehicle_cli)
    t4 = rsub.add_parser(
        "table-iv", help="001 Table IV: merry-go-round speeds of the four modules at four motor speeds")
    merry_go_round.add_reproduce_arguments(t4)
    t4.set_defaults(func=merry_go_round.run_reproduce_cli)
