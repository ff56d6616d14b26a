"""Compiled (numba) plant work of the MuJoCo vehicles: drag, one inner step, one law period.

The controller's maths lives in :mod:`ptf_controllers.cascade_kernel`; this module is
the plant's side of the compiled inner loop: it reads MuJoCo's ``qpos``/``qvel`` views,
runs the controller core on them, applies a rotor-loss fault, and writes ``ctrl`` and
``xfrc_applied`` (drag and the force disturbance; the drag takes the body rotations the
controller core computed for the same state, :func:`drag_forces_rotated`). :class:`ptf_mujoco.plant.mujoco_plant.MujocoPlant`
uses it with the compiled backend; its numpy path does the same with the controller's
numpy code (tests/test_cascade_kernel.py compares its drag with :class:`ptf_mujoco.vehicle.aero.DragModel`).

:func:`plant_period` runs a whole law period in one call: its inner steps, each
followed by MuJoCo's C ``mj_step`` called directly (its address from
:func:`mj_step_address`, passed as an integer, so the compiled code holds no
process-specific pointer and stays in numba's on-disk cache), then the period's
book-keeping (:func:`period_end`): the state read-back, the separation prefilter and
the cheap combined test of the run's envelope. tests/test_plant_kernel.py holds it
bit-identical to the loop of one compiled inner step per Python iteration.

After every ``mj_step`` the contacts are checked (:func:`physics_steps`): MuJoCo's
contact count is read through a view (:func:`ncon_view`), and only where it is above
zero are the contacts looked through for two vehicles' hulls (:func:`vehicle_contact`,
reading MuJoCo's contact array where :func:`contact_layout` found it). The first such
contact is recorded with its physics step, for the plant to report at the period's end
(tests/test_contacts_step.py holds the step to MuJoCo's own contacts).
"""

from __future__ import annotations

import ctypes
import functools
import glob
import math
import os

import numpy as np
from llvmlite import ir  # numba's code generator
from numba import njit, types
from numba.extending import intrinsic

# importing the controller kernel points numba's cache at the user folder (jit_cache),
# before the decorators below run
from ptf_controllers.cascade_kernel import P_KP_POS, control_core, rotation_of

#: :func:`period_end` status bit: some pairs' bounding spheres are within the margin,
#: their exact hull distances are wanted (``close`` lists them, ``gap`` holds every
#: pair's lower bound).
PERIOD_CLOSE = 1
#: :func:`period_end` status bit: a new smallest lower bound of the separation (of the
#: pairs outside the margin), in ``sep_out`` (distance [m], pair index).
PERIOD_BOUND = 2
#: :func:`period_end` status bit: the cheap combined test of the envelope tripped (the
#: state is not finite, a fatal MuJoCo warning, too low, flipped or beyond the bound):
#: the detailed checks are to name the cause.
PERIOD_TRIP = 4


@njit(cache=True, inline="always")
def _drag_row(xfrc, i, r, w0, w1, w2, lin0, lin1, lin2, quad0, quad1, quad2):  # pragma: no cover - compiled
    """Drag on body ``i`` into ``xfrc[i]`` from its rotation ``r`` (nine floats, row-major)
    and the air velocity relative to it ``w`` (world frame) [m/s]."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    v0 = w0 * r00 + w1 * r10 + w2 * r20
    v1 = w0 * r01 + w1 * r11 + w2 * r21
    v2 = w0 * r02 + w1 * r12 + w2 * r22
    speed = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    fb0 = v0 * (lin0 + quad0 * speed)
    fb1 = v1 * (lin1 + quad1 * speed)
    fb2 = v2 * (lin2 + quad2 * speed)
    xfrc[i, 0] = r00 * fb0 + r01 * fb1 + r02 * fb2
    xfrc[i, 1] = r10 * fb0 + r11 * fb1 + r12 * fb2
    xfrc[i, 2] = r20 * fb0 + r21 * fb1 + r22 * fb2


@njit(cache=True, error_model="numpy")
def drag_forces(qpos, qvel, air, drag, xfrc):  # pragma: no cover - compiled
    """Aerodynamic drag on every body, written into ``xfrc`` (M, 3) [N, world frame].

    The same law and operations as ``ptf_mujoco.vehicle.aero.DragModel.force`` with the body
    rotations given: ``v = R^T (v_air - v_body)``, ``f_b = v (k_lin + k_quad |v|)`` per
    body axis, ``f = R f_b``.

    Parameters
    ----------
    qpos, qvel : (M, 7), (M, 6) ndarray
        Free-joint rows (position, quaternion w x y z; world linear velocity, ...).
    air : (M, 3) ndarray
        Air velocity at each body [m/s, world frame] (zeros: still air).
    drag : (2, 3) ndarray
        Body-axis coefficients: row 0 linear [N/(m/s)], row 1 quadratic [N/(m/s)^2].
    xfrc : (M, 3) ndarray
        Out: the force rows.
    """
    lin0, lin1, lin2 = drag[0, 0], drag[0, 1], drag[0, 2]
    quad0, quad1, quad2 = drag[1, 0], drag[1, 1], drag[1, 2]
    for i in range(qpos.shape[0]):
        _drag_row(xfrc, i, rotation_of(qpos, i), air[i, 0] - qvel[i, 0], air[i, 1] - qvel[i, 1],
                  air[i, 2] - qvel[i, 2], lin0, lin1, lin2, quad0, quad1, quad2)


@njit(cache=True, error_model="numpy")
def drag_forces_rotated(rot, qvel, air, drag, xfrc):  # pragma: no cover - compiled
    """:func:`drag_forces` with the body rotations given, ``rot`` (M, 9) row-major.

    With the rotations that :func:`ptf_controllers.cascade_kernel.control_core` wrote
    for the same ``qpos`` the forces are those of :func:`drag_forces`, bit for bit
    (the same operations on the same rotation entries).
    """
    lin0, lin1, lin2 = drag[0, 0], drag[0, 1], drag[0, 2]
    quad0, quad1, quad2 = drag[1, 0], drag[1, 1], drag[1, 2]
    for i in range(rot.shape[0]):
        r = (rot[i, 0], rot[i, 1], rot[i, 2], rot[i, 3], rot[i, 4], rot[i, 5], rot[i, 6], rot[i, 7], rot[i, 8])
        _drag_row(xfrc, i, r, air[i, 0] - qvel[i, 0], air[i, 1] - qvel[i, 1], air[i, 2] - qvel[i, 2],
                  lin0, lin1, lin2, quad0, quad1, quad2)


@njit(cache=True, error_model="numpy")
def plant_inner_step(par, kv, qpos, qvel, cmdff, ref, k, flags, dt, integ, pref, rotor_est,
                     thrust, status, out, rot, sat_count, ctrl, loss, t, xfrc,
                     force, air, drag):  # pragma: no cover - compiled
    """One inner-loop step of a swarm whose state and controls are MuJoCo buffer views.

    Forms the leader's (row 0) position-mode command ``kp (p_ref - p) + v_ref`` with
    acceleration feed-forward ``a_ref``, runs the law in velocity mode with acceleration
    feed-forward for all rows, applies a partial rotor loss, writes the controls and the
    applied forces: every body's drag (:func:`drag_forces`, from the rotations the law
    computed) plus, when ``force`` has rows, the followers' force disturbance.

    Parameters
    ----------
    par, kv, flags, dt, integ, pref, thrust, status, out
        As :func:`cascade_step`; ``flags`` must include ``F_ACC_FF``.
    qpos, qvel : (M, 7), (M, 6) ndarray
        Free-joint rows of MuJoCo's ``qpos`` and ``qvel``.
    cmdff : (2, M, 3) ndarray
        Velocity commands and acceleration feed-forward; row 0 of each is written here.
    ref : (3, K, 3) ndarray
        The leader's tabulated position, velocity and acceleration.
    k : int
        Row of ``ref`` (and ``force``) of this step.
    rotor_est : (M, 4) ndarray
        Rotor-thrust estimate, read and updated in place (with ``F_LAG``).
    rot : (M, 9) ndarray
        Out: the vehicles' rotation matrices (as ``control_core`` writes them).
    sat_count : (M,) ndarray
        Incremented where the update was saturated.
    ctrl : (M, 4) ndarray
        MuJoCo's control rows, written.
    loss : (4,) ndarray
        Rotor loss ``start, row, rotor column, factor``; ``start = inf`` for none.
    t : float
        Time of this step [s] (the loss acts from ``start`` on).
    xfrc : (M, 3) ndarray
        Force rows of ``xfrc_applied``, written.
    force : (K', 3) ndarray
        Tabulated force disturbance of the followers (K' = 0: none).
    air, drag : (M, 3), (2, 3) ndarray
        Air velocity at each body and drag coefficients, as :func:`drag_forces`.
    """
    m = qpos.shape[0]
    cmd = cmdff[0]
    aff = cmdff[1]
    for a in range(3):
        c = ref[0, k, a] - qpos[0, a]
        c *= par[P_KP_POS + a]
        c += ref[1, k, a]
        cmd[0, a] = c
        aff[0, a] = ref[2, k, a]
    control_core(par, kv, qpos, qvel, cmd, aff, aff, rotor_est, flags, dt, integ, pref, rotor_est,
                 thrust, status, out, rot)
    if t >= loss[0]:
        row = int(loss[1])
        col = int(loss[2])
        thrust[row, col] *= loss[3]
    for i in range(m):
        for a in range(4):
            ctrl[i, a] = thrust[i, a]
        if status[3, i]:
            sat_count[i] += 1.0
    drag_forces_rotated(rot, qvel, air, drag, xfrc)
    if force.shape[0] > 0:
        for i in range(1, m):
            for a in range(3):
                xfrc[i, a] += force[k, a]


@njit(cache=True)
def downwash_into(qpos, act_force, dw, xfrc):  # pragma: no cover - compiled
    """Add each vehicle's downwash force into ``xfrc`` (:class:`ptf_mujoco.vehicle.downwash.DownwashModel`).

    Parameters
    ----------
    qpos : (M, 7) ndarray
        Free-joint rows (positions in the first three columns) [m].
    act_force : (M, 4) ndarray
        The rotor thrusts MuJoCo applies [N].
    dw : (3,) ndarray
        ``DownwashModel.coefficients``: spread [-], origin [m], span radius [m].
    xfrc : (M, 3) ndarray
        Force rows of ``xfrc_applied`` [N], added to (z only).
    """
    m = qpos.shape[0]
    spread, origin, span = dw[0], dw[1], dw[2]
    span2 = span * span
    for lo in range(m):
        f = 0.0
        for up in range(m):
            dz = qpos[up, 2] - qpos[lo, 2]
            if not dz > 0.0:
                continue
            s = spread * (dz + origin)
            s2 = s * s
            dx = qpos[up, 0] - qpos[lo, 0]
            dy = qpos[up, 1] - qpos[lo, 1]
            share = -math.expm1(-span2 / s2) * math.exp(-(dx * dx + dy * dy) / s2)
            f += share * (act_force[up, 0] + act_force[up, 1] + act_force[up, 2] + act_force[up, 3])
        xfrc[lo, 2] -= f


# --------------------------------------------------------------------------- law period
@functools.lru_cache(maxsize=None)
def mj_step_address() -> int | None:
    """Address of MuJoCo's C function ``mj_step`` in the library the bindings loaded.

    :func:`mj_function_address` of ``"mj_step"``; see there.
    """
    return mj_function_address("mj_step")


@functools.lru_cache(maxsize=None)
def mj_function_address(name: str) -> int | None:
    """Address of MuJoCo's C function ``name`` in the library the bindings loaded.

    The library is looked up next to the ``mujoco`` package (``libmujoco.so.<version>``
    on Linux, ``libmujoco.<version>.dylib`` on macOS) and opened only if this process has
    loaded it already (``RTLD_NOLOAD``), so the function is the one the bindings call,
    working on the same ``mjModel``/``mjData``.

    Returns
    -------
    int or None
        The function's address, or None where no such library is found or loaded (the
        plant then calls MuJoCo through its Python bindings).

    Notes
    -----
    Called this way, a function such as ``mj_step`` bypasses the bindings' error intercept: a MuJoCo
    *error* (``mju_error``, e.g. an exhausted arena, not the warnings the plant checks)
    ends the process with MuJoCo's message instead of raising ``mujoco.FatalError``.
    """
    import mujoco

    folder = os.path.dirname(mujoco.__file__)
    version = mujoco.__version__
    found = []
    for pattern in (f"libmujoco.so.{version}", f"libmujoco.{version}.dylib"):
        found += glob.glob(os.path.join(folder, pattern))
    noload = getattr(os, "RTLD_NOLOAD", None)
    if not found or noload is None:
        return None
    try:
        lib = ctypes.CDLL(found[0], mode=noload | getattr(os, "RTLD_NOW", 2))
        fn = getattr(lib, name)
    except (OSError, AttributeError):
        return None
    return ctypes.cast(fn, ctypes.c_void_p).value


@intrinsic
def _call_mj_step(typingctx, fn, model, data):  # pragma: no cover - compiled
    """``fn(model, data)`` for a C function ``void fn(const mjModel*, mjData*)`` at address ``fn``.

    The three addresses are integers at run time, so nothing specific to one process
    is compiled in (the caller can be cached on disk).
    """
    if not all(isinstance(a, types.Integer) for a in (fn, model, data)):
        return None

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr)])
        return context.get_dummy_value()

    return types.void(fn, model, data), codegen


@intrinsic
def _call_geom_distance(typingctx, fn, model, data, geom1, geom2, distmax):  # pragma: no cover - compiled
    """``fn(model, data, geom1, geom2, distmax, NULL)`` for MuJoCo's ``mj_geomDistance`` at address ``fn``.

    ``mjtNum mj_geomDistance(const mjModel*, const mjData*, int geom1, int geom2,
    mjtNum distmax, mjtNum fromto[6])``, with no ``fromto`` wanted; returns the distance.
    """
    if not all(isinstance(a, types.Integer) for a in (fn, model, data, geom1, geom2)):
        return None
    if not isinstance(distmax, types.Float):
        return None

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        dbl, i32 = ir.DoubleType(), ir.IntType(32)
        fnty = ir.FunctionType(dbl, [ptr, ptr, i32, i32, dbl, dbl.as_pointer()])
        target = builder.inttoptr(args[0], fnty.as_pointer())

        def as_int(v):  # a geom id as C's int
            w = v.type.width
            return builder.trunc(v, i32) if w > 32 else builder.sext(v, i32) if w < 32 else v

        g1, g2 = as_int(args[3]), as_int(args[4])
        dmax = context.cast(builder, args[5], signature.args[5], types.float64)
        return builder.call(target, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr), g1, g2, dmax,
                                     ir.Constant(dbl.as_pointer(), None)])

    return types.float64(fn, model, data, geom1, geom2, distmax), codegen


def ncon_view(model, data) -> np.ndarray | None:
    """A (1,) int32 array viewing ``data.ncon`` (MuJoCo's count of detected contacts) in place.

    Compiled code reads MuJoCo's arrays through numpy views; ``ncon`` is a plain field
    of the ``mjData`` struct, which the bindings expose only as a Python int. Its place
    is found, not assumed: among the int32 slots between the struct's timer statistics
    and its energy (two arrays the bindings do view in place, so every slot between them
    lies inside the struct), it is the one slot that equals ``ncon`` in a scratch
    ``mjData`` without contacts and with two different numbers of them (:func:`_probe`:
    spheres set into each other; the struct's layout is the library's, whatever the
    model). Returns None where no single slot matches (the caller then reads
    ``data.ncon`` from Python).
    """
    global _NCON_OFFSET
    base = data._address
    if _NCON_OFFSET is None:
        found = _find_ncon_offset()
        if not found:
            return None
        _NCON_OFFSET = found
    view = np.ctypeslib.as_array((ctypes.c_int32 * 1).from_address(base + _NCON_OFFSET))
    return view if int(view[0]) == data.ncon else None


#: Byte offset of ``ncon`` in ``mjData`` (the same for every ``mjData`` of the loaded
#: library), once :func:`_find_ncon_offset` found it (None until then).
_NCON_OFFSET: int | None = None


def _addr(a: np.ndarray) -> int:
    """Address of a numpy view's first element."""
    return int(a.__array_interface__["data"][0])


@functools.lru_cache(maxsize=None)
def _probe():
    """A scratch model and ``mjData`` for the searches of MuJoCo's struct layout: four free
    spheres (radius 0.1 m) that collide with each other."""
    import mujoco

    bodies = "".join(f'<body pos="{10 * i} 0 10"><freejoint/><geom type="sphere" size="0.1"/></body>'
                     for i in range(4))
    model = mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{bodies}</worldbody></mujoco>")
    return model, mujoco.MjData(model)


def _touching(touching: int):
    """:func:`_probe`'s ``mjData`` with its spheres 10 m apart, 10 m up, but ``touching`` of
    them set into sphere 0 (1 cm apart each), kinematics and collisions done
    (``mj_forward``): 0, 1 and 3 contacts for 0, 1 and 2 touching."""
    import mujoco

    model, scratch = _probe()
    mujoco.mj_resetData(model, scratch)
    for i in range(4):
        scratch.qpos[7 * i:7 * i + 7] = (10.0 * i, 0.0, 10.0, 1.0, 0.0, 0.0, 0.0)
    for i in range(touching):
        scratch.qpos[7 * (i + 1):7 * (i + 1) + 3] = (0.01 * (i + 1), 0.0, 10.0)
    mujoco.mj_forward(model, scratch)
    return scratch


def _find_ncon_offset() -> int:
    """:func:`ncon_view`'s search; the offset in bytes, or 0 where it fails."""
    scratch = _probe()[1]
    base = scratch._address
    lo = _addr(scratch.timer.duration) - base
    hi = _addr(scratch.energy) - base
    if not 0 < lo < hi or (hi - lo) % 4:
        return 0
    slots = (ctypes.c_int32 * ((hi - lo) // 4)).from_address(base + lo)
    candidates = None
    counts = set()
    for touching in (0, 1, 2):
        _touching(touching)
        counts.add(scratch.ncon)
        match = {k for k in range(len(slots)) if slots[k] == scratch.ncon}
        candidates = match if candidates is None else candidates & match
    if len(counts) != 3 or len(candidates or ()) != 1:
        return 0  # the counts do not tell the slots apart
    (k,) = candidates
    return lo + 4 * k


def contact_layout(model, data) -> np.ndarray | None:
    """Where compiled code finds MuJoCo's contacts: (4,) int64, or None where not found.

    Entries: the byte offset in ``mjData`` of its ``contact`` pointer (the array of the
    ``ncon`` detected contacts, in the arena), the size of one ``mjContact`` (the
    stride of the bindings' ``contact`` views), and the byte offsets in it of
    ``geom[0]`` and ``exclude``. The struct's sizes come from the bindings' views of a
    scratch ``mjData`` with contacts (:func:`_probe`); the pointer's place from the
    struct's layout (``mjdata.h``): after ``energy`` come the pointers ``buffer``,
    ``arena``, ``qpos`` and more, ``contact`` the first of them that points into the
    arena. It is the first slot from ``qpos`` on that holds the scratch's contact
    address (the pointers before it point into the main buffer), the same with two
    different numbers of contacts, and ``data`` has its ``qpos`` pointer where the
    scratch has its own. None where any of this does not hold (the plant then checks
    contacts from Python). ``model`` is ``data``'s (the layout is the library's).
    """
    global _CONTACT_LAYOUT
    if _CONTACT_LAYOUT is None:
        _CONTACT_LAYOUT = _find_contact_layout()
    if not _CONTACT_LAYOUT:
        return None
    qpos_slot = ctypes.c_uint64.from_address(data._address + _CONTACT_LAYOUT[4]).value
    if model.nq == 0 or qpos_slot != _addr(data.qpos):
        return None
    return np.array(_CONTACT_LAYOUT[:4], dtype=np.int64)


#: :func:`contact_layout`'s finding for the loaded library (None until searched; an
#: empty tuple where the search failed): the contact pointer's offset, the stride, the
#: geom and exclude offsets, the qpos pointer's offset [bytes].
_CONTACT_LAYOUT: tuple | None = None


def _find_contact_layout() -> tuple:
    """:func:`contact_layout`'s search on :func:`_probe`'s ``mjData``; an empty tuple where it fails."""
    scratch = _probe()[1]
    base = scratch._address
    qpos_off = _addr(scratch.energy) + scratch.energy.nbytes + 16 - base  # buffer, arena, then qpos
    if ctypes.c_uint64.from_address(base + qpos_off).value != _addr(scratch.qpos):
        return ()
    found = None
    for touching in (1, 2):
        _touching(touching)
        if scratch.ncon < touching:
            return ()
        con = scratch.contact
        first = _addr(con.dist)  # dist is the struct's first field
        stride = con.geom.strides[0]
        layout = (stride, _addr(con.geom) - first, _addr(con.exclude) - first)
        if con.dist.strides[0] != stride or con.exclude.strides[0] != stride or con.geom.strides[1] != 4:
            return ()
        slot = None
        for k in range(512):  # stops at the first match: within the struct's pointers
            off = qpos_off + 8 * k
            if ctypes.c_uint64.from_address(base + off).value == first:
                slot = off
                break
        if slot is None or (found is not None and found != (slot, *layout)):
            return ()
        found = (slot, *layout)
        # the offsets read back what the views show, contact by contact
        for c in range(scratch.ncon):
            p = first + c * stride
            g = (ctypes.c_int32.from_address(p + layout[1]).value, ctypes.c_int32.from_address(p + layout[1] + 4).value)
            if g != tuple(int(x) for x in con.geom[c]) or ctypes.c_int32.from_address(p + layout[2]).value != con.exclude[c]:
                return ()
    return (*found, qpos_off)


@intrinsic
def _load_i64(typingctx, addr):  # pragma: no cover - compiled
    """The 64-bit integer stored at address ``addr`` (an integer at run time)."""
    if not isinstance(addr, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        return builder.load(builder.inttoptr(args[0], i64.as_pointer()))

    return types.int64(addr), codegen


@intrinsic
def _load_i32(typingctx, addr):  # pragma: no cover - compiled
    """The 32-bit integer (C's int) stored at address ``addr``, widened to int64."""
    if not isinstance(addr, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        i32 = ir.IntType(32)
        return builder.sext(builder.load(builder.inttoptr(args[0], i32.as_pointer())), ir.IntType(64))

    return types.int64(addr), codegen


@njit(cache=True)
def vehicle_contact(data, layout, n, geom_vehicle, step, hit):  # pragma: no cover - compiled
    """Record the first contact between two vehicles' hulls among MuJoCo's ``n`` contacts.

    ``MujocoPlant._vehicle_contact`` compiled: a contact counts when both its geoms
    belong to vehicles (``geom_vehicle`` >= 0), two different ones, and MuJoCo does not
    exclude it (``exclude == 0``; a contact in the margin's gap is no touch). Contacts
    with the ground, within one vehicle or of flex elements (geom id -1) do not.

    Parameters
    ----------
    data : int
        Address of the ``mjData``.
    layout : (4,) int64 ndarray
        :func:`contact_layout`.
    n : int
        MuJoCo's contact count ``ncon``.
    geom_vehicle : (ngeom,) int64 ndarray
        The vehicle row of each geom, -1 for none (``VehicleHulls.geom_vehicle``).
    step : int
        The physics step of the state whose contacts these are (recorded with them).
    hit : (3,) int64 ndarray
        Out, where a hull contact is found: the step and the two vehicle rows (smaller first).
    """
    base = _load_i64(data + layout[0])
    stride, g_off, x_off = layout[1], layout[2], layout[3]
    ng = geom_vehicle.shape[0]
    for c in range(n):
        p = base + c * stride
        if _load_i32(p + x_off) != 0:
            continue
        g1 = _load_i32(p + g_off)
        g2 = _load_i32(p + g_off + 4)
        if g1 < 0 or g2 < 0 or g1 >= ng or g2 >= ng:
            continue
        a = geom_vehicle[g1]
        b = geom_vehicle[g2]
        if a >= 0 and b >= 0 and a != b:
            hit[0] = step
            hit[1] = min(a, b)
            hit[2] = max(a, b)
            return


@njit(cache=True)
def physics_steps(mj, n_physics, k_physics, ncon, contacts, geom_vehicle, hit):  # pragma: no cover - compiled
    """``n_physics`` calls of MuJoCo's ``mj_step``, each followed by the contact check.

    After each step MuJoCo's contact count is read (``ncon``, a view); only where it is
    above zero, and no hull contact is recorded yet, are the contacts looked through
    (:func:`vehicle_contact`). MuJoCo's contacts after an ``mj_step`` are those of the
    state the step started from (collision detection runs in its ``mj_forward``, before
    the integration), so a contact found after step ``k_physics + s`` is recorded with
    step ``k_physics + s``: the time of the state that touches.

    Parameters
    ----------
    mj : (3,) int64 ndarray
        Addresses of ``mj_step``, the ``mjModel`` and the ``mjData``.
    n_physics : int
        Physics steps [-].
    k_physics : int
        Physics steps taken before the first [-].
    ncon : (1,) int32 ndarray
        A view of ``mjData.ncon`` (:func:`ncon_view`).
    contacts, geom_vehicle, hit
        As :func:`vehicle_contact` takes them (``hit[0] < 0``: none recorded yet).
    """
    for s in range(n_physics):
        _call_mj_step(mj[0], mj[1], mj[2])
        if ncon[0] > 0 and hit[0] < 0:
            vehicle_contact(mj[2], contacts, ncon[0], geom_vehicle, k_physics + s, hit)


@njit(cache=True)
def exact_separation(mj_kin, mj_dist, model, data, close, n_close, gap, rsum, geom_start, geom_ab, t,
                     best):  # pragma: no cover - compiled
    """The exact hull distances of the pairs ``close[:n_close]``, into the smallest one seen.

    ``MujocoPlant._exact_separation`` compiled: ``mj_kinematics`` on the current state,
    then ``mj_geomDistance`` of each close pair's geom pairs, within ``gap + 2 rsum``
    (above any hull distance of the pair); the first strictly smaller distance replaces
    ``best``.

    Parameters
    ----------
    mj_kin, mj_dist : int
        Addresses of MuJoCo's ``mj_kinematics`` and ``mj_geomDistance``.
    model, data : int
        Addresses of the ``mjModel`` and ``mjData``.
    close : (P,) int64 ndarray
        Pair indices, the first ``n_close`` of them wanted (:func:`period_end`).
    gap, rsum : (P,) ndarray
        Each pair's lower bound and its bounding radii's sum [m].
    geom_start : (P + 1,) int64 ndarray
        Pair q's geom pairs are rows ``geom_start[q] .. geom_start[q + 1] - 1`` of ``geom_ab``.
    geom_ab : (G, 2) int64 ndarray
        Geom ids of each geom pair.
    t : float
        The time of the state [s].
    best : (3,) ndarray
        In and out: the smallest exact distance [m], its pair, its time [s].
    """
    _call_mj_step(mj_kin, model, data)
    for c in range(n_close):
        q = close[c]
        r = gap[q] + 2.0 * rsum[q]
        dist = math.inf
        for g in range(geom_start[q], geom_start[q + 1]):
            dg = _call_geom_distance(mj_dist, model, data, geom_ab[g, 0], geom_ab[g, 1], r)
            if g == geom_start[q] or dg < dist:
                dist = dg
        if dist < best[0]:
            best[0] = dist
            best[1] = q
            best[2] = t


@njit(cache=True, error_model="numpy")
def plant_steps(par, kv, qpos, qvel, cmdff, ref, k, n_steps, flags, dt, integ, pref, rotor_est,
                thrust, status, out, rot, sat_count, ctrl, loss, xfrc, force, air, drag,
                mj, n_physics, k_physics, physics_dt, dw, act_force,
                ncon, contacts, geom_vehicle, hit):  # pragma: no cover - compiled
    """``n_steps`` inner steps, each :func:`plant_inner_step` then ``n_physics`` ``mj_step`` calls.

    The contacts are checked after every ``mj_step`` (:func:`physics_steps`): the first
    contact between two vehicles' hulls is recorded in ``hit`` with its physics step,
    and the steps go on to the end (the caller reports it).

    Parameters
    ----------
    par, kv, qpos, qvel, cmdff, ref, flags, dt, integ, pref, rotor_est, thrust, status,
    out, rot, sat_count, ctrl, loss, xfrc, force, air, drag
        As :func:`plant_inner_step` (``air`` is held over the steps).
    k : int
        Row of ``ref`` (and ``force``) of the first step; the steps use rows
        ``k .. k + n_steps - 1``.
    n_steps : int
        Inner steps [-].
    mj : (3,) int64 ndarray
        Addresses of ``mj_step`` (:func:`mj_step_address`), the ``mjModel`` and the
        ``mjData`` whose buffers ``qpos``, ``qvel``, ``ctrl`` and ``xfrc`` view.
    n_physics : int
        Physics steps per inner step [-].
    k_physics : int
        Physics steps taken before the first inner step [-]; inner step ``s`` runs at
        ``t = (k_physics + s n_physics) physics_dt`` (the time of the rotor loss test).
    physics_dt : float
        Physics time step [s].
    dw : (3,) or (0,) ndarray
        The downwash coefficients (:func:`downwash_into`); empty: no downwash.
    act_force : (M, 4) ndarray
        The rotor thrusts MuJoCo applies [N] (a view of ``actuator_force``), for the downwash.
    ncon, contacts, geom_vehicle, hit
        The contact check's, as :func:`physics_steps` takes them.
    """
    for s in range(n_steps):
        t = (k_physics + s * n_physics) * physics_dt
        plant_inner_step(par, kv, qpos, qvel, cmdff, ref, k + s, flags, dt, integ, pref, rotor_est,
                         thrust, status, out, rot, sat_count, ctrl, loss, t, xfrc, force, air, drag)
        if dw.shape[0] > 0:
            downwash_into(qpos, act_force, dw, xfrc)
        physics_steps(mj, n_physics, k_physics + s * n_physics, ncon, contacts, geom_vehicle, hit)


@njit(cache=True)
def period_end(qpos, qvel, state, pairs, rsum, gap, close, bound, sep_out, warn, fatal,
               limits):  # pragma: no cover - compiled
    """Book-keeping after a law period: state read-back, separation prefilter, cheap check.

    The same tests as the numpy code of ``MujocoPlant._track_separation`` (prefilter)
    and ``MujocoPlant._within_envelope`` (element by element here, no sums over the
    state), with the same first-minimum and NaN rules. Squared distances are summed as
    ``(x^2 + z^2) + y^2``, the order in which numpy's ``einsum`` adds three terms with
    its AVX kernels, so that the gaps, and the separation report, are bit-identical
    to the numpy code's.

    Parameters
    ----------
    qpos, qvel : (M, 7), (M, 6) ndarray
        Free-joint rows: all of MuJoCo's ``qpos`` and ``qvel``.
    state : (2, M, 3) ndarray
        Out: positions [m] and linear velocities [m/s] (copies).
    pairs : (2, P) int64 ndarray
        Rows of the two vehicles of each pair.
    rsum : (P,) ndarray
        Sum of the pair's bounding radii [m].
    gap : (P,) ndarray
        Out: centre distance minus ``rsum`` of each pair [m], a lower bound of its hull
        distance.
    close : (P,) int64 ndarray
        Out, with ``PERIOD_CLOSE``: the pairs whose gap is below the margin, in order,
        in the first ``sep_out[2]`` entries.
    bound : float
        Smallest lower bound recorded so far [m] (``inf`` for none).
    sep_out : (3,) ndarray
        Out: with ``PERIOD_BOUND`` the new smallest bound [m] and its pair index (the
        smallest gap of the pairs outside the margin, where it is below ``bound``);
        with ``PERIOD_CLOSE`` the number of pairs in ``close``.
    warn : (W,) int ndarray
        MuJoCo's warning counts (``data.warning.number``, a view).
    fatal : (F,) int64 ndarray
        Indices into ``warn`` of the warnings that end a run.
    limits : (3,) ndarray
        Lowest altitude [m], squared distance bound from the leader [m^2], prefilter
        margin [m].

    Returns
    -------
    int
        Or-ed status bits ``PERIOD_CLOSE``, ``PERIOD_BOUND``, ``PERIOD_TRIP``.
    """
    m = qpos.shape[0]
    for i in range(m):
        for a in range(3):
            state[0, i, a] = qpos[i, a]
            state[1, i, a] = qvel[i, a]
    code = 0
    # separation prefilter: the first smallest gap; a NaN gap (a diverged state) skips it
    n_pairs = rsum.shape[0]
    best = math.inf
    best_q = -1
    nan_seen = False
    for q in range(n_pairs):
        i = pairs[0, q]
        j = pairs[1, q]
        dx = state[0, i, 0] - state[0, j, 0]
        dy = state[0, i, 1] - state[0, j, 1]
        dz = state[0, i, 2] - state[0, j, 2]
        g = math.sqrt((dx * dx + dz * dz) + dy * dy) - rsum[q]
        gap[q] = g
        if g != g:
            nan_seen = True
        elif g < best:
            best = g
            best_q = q
    if n_pairs > 0 and not nan_seen:
        margin = limits[2]
        if best < margin:
            # the pairs within the margin go to the exact distance; the bound comes
            # from the others
            code |= PERIOD_CLOSE
            n_close = 0
            best = math.inf
            best_q = -1
            for q in range(n_pairs):
                g = gap[q]
                if g < margin:
                    close[n_close] = q
                    n_close += 1
                elif g < best:
                    best = g
                    best_q = q
            sep_out[2] = n_close
        if best < bound:
            sep_out[0] = best
            sep_out[1] = best_q
            code |= PERIOD_BOUND
    # the envelope: finite state, no fatal warning, altitude, upright, within the bound
    trip = False
    for i in range(m):
        for a in range(7):
            if not math.isfinite(qpos[i, a]):
                trip = True
        for a in range(6):
            if not math.isfinite(qvel[i, a]):
                trip = True
    for w in range(fatal.shape[0]):
        if warn[fatal[w]] != 0:
            trip = True
    z_min = limits[0]
    bound_sq = limits[1]
    for i in range(m):
        if not state[0, i, 2] >= z_min:
            trip = True
        # body z axis points down <=> 1 - 2 (qx^2 + qy^2) < 0; the margin sends
        # borderline cases to the exact test
        qx = qpos[i, 4]
        qy = qpos[i, 5]
        if not qx * qx + qy * qy < 0.5 - 1e-9:
            trip = True
        rx = state[0, i, 0] - state[0, 0, 0]
        ry = state[0, i, 1] - state[0, 0, 1]
        rz = state[0, i, 2] - state[0, 0, 2]
        if not (rx * rx + rz * rz) + ry * ry <= bound_sq:
            trip = True
    if trip:
        code |= PERIOD_TRIP
    return code


@njit(cache=True, error_model="numpy")
def plant_period(par, kv, qpos, qvel, cmdff, ref, k, n_steps, flags, dt, integ, pref, rotor_est,
                 thrust, status, out, rot, sat_count, ctrl, loss, xfrc, force, air, drag,
                 mj, n_physics, k_physics, physics_dt, dw, act_force, ncon, contacts, geom_vehicle, hit,
                 state, pairs, rsum, gap, close, bound, sep_out, warn, fatal, limits):  # pragma: no cover - compiled
    """The rest of a law period in one call: :func:`plant_steps`, then :func:`period_end`.

    Arguments as those two functions take them; returns :func:`period_end`'s status
    (a hull contact is in ``hit``, for the caller to report).
    """
    plant_steps(par, kv, qpos, qvel, cmdff, ref, k, n_steps, flags, dt, integ, pref, rotor_est,
                thrust, status, out, rot, sat_count, ctrl, loss, xfrc, force, air, drag,
                mj, n_physics, k_physics, physics_dt, dw, act_force, ncon, contacts, geom_vehicle, hit)
    return period_end(qpos, qvel, state, pairs, rsum, gap, close, bound, sep_out, warn, fatal, limits)
