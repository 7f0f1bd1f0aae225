"""
A parameter table entry as a ROS parameter: the one helper every node declares with.

Each node has one table of :class:`gear_rig_sim.model.params.Param` (the sim's in
``model/params.py``, the sweep's in ``sweep/settings.py``, the recorder's in
``bag/settings.py``). This module turns it into declarations with descriptors, and checks what
comes in by every route against the same table:

* overrides from ``--params-file`` and ``-p`` are checked *before* anything is declared, so an
  unknown name, a wrong type or a value out of range is one :class:`ParameterError` naming the
  parameter (``main`` turns it into exit 2), never an rclpy traceback;
* a live ``set_parameters`` is typed by the table: an integer is taken for a float parameter
  (``ros2 param set /sim_node clutch_stiffness 20000`` sends one) and an integral float for an
  integer parameter, which then reads back as an integer.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterNotDeclaredException, ParameterUninitializedException
from rclpy.parameter import Parameter

from ..model.params import Param, ParameterError, describe

ROS_TYPES = {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER,
             bool: Parameter.Type.BOOL, str: Parameter.Type.STRING,
             list: Parameter.Type.STRING_ARRAY}
#: parameters rclpy declares on every node itself
ROS_OWN = frozenset(('use_sim_time', 'start_type_description_service'))


def descriptor(p: Param) -> ParameterDescriptor:
    """
    Return the ROS descriptor of a table entry: description with units, range and choices.

    Typing is checked by the table rather than by rclpy (``dynamic_typing``), so that a value of
    the wrong type is refused with a reason that names the parameter and the type it needs.
    """
    d = ParameterDescriptor(name=p.name, type=ROS_TYPES[p.type].value,
                            description=describe(p), dynamic_typing=True, read_only=p.read_only)
    if p.type is float and p.minimum is not None and p.maximum is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(p.minimum),
                                                     to_value=float(p.maximum), step=0.0)]
    elif p.type is int and p.minimum is not None and p.maximum is not None:
        d.integer_range = [IntegerRange(from_value=int(p.minimum), to_value=int(p.maximum),
                                        step=1)]
    if p.choices:
        d.additional_constraints = 'one of: ' + ', '.join(map(repr, p.choices))
    return d


def as_ros(p: Param, value: Any) -> Parameter:
    return Parameter(p.name, ROS_TYPES[p.type], value)


def check_overrides(node, table: Mapping[str, Param]) -> dict[str, Any]:
    """
    Check the node's ``--params-file`` and ``-p`` values against ``table``; coerce them.

    Raises :class:`ParameterError` for the first unknown name, wrong type or bad value. The
    coerced values replace the overrides, so that a parameter declared from them has the table's
    type (``gear1_teeth:=60.0`` reads back as the integer 60).
    """
    # rclpy keeps this node's overrides (params files and -p, already matched to the node's
    # name) in Node._parameter_overrides until each parameter is declared
    overrides = node._parameter_overrides
    checked = {}
    for name, prm in list(overrides.items()):
        if name in ROS_OWN:
            continue
        spec = table.get(name)
        if spec is None:
            raise ParameterError(name, f'unknown parameter of {node.get_name()} (from a params '
                                 'file or -p)')
        checked[name] = spec.check(prm.value)
        overrides[name] = as_ros(spec, checked[name])
    return checked


def declare_table(node, table: Iterable[Param]) -> dict[str, Any]:
    """Check the overrides, declare every entry with its descriptor; the values in force."""
    table = tuple(table)
    check_overrides(node, {p.name: p for p in table})
    for p in table:
        if p.type is list and not p.default:
            # rclpy types an empty list as a byte array: declare by type (statically), then
            # set it
            d = descriptor(p)
            d.dynamic_typing = False
            node.declare_parameter(p.name, Parameter.Type.STRING_ARRAY, d)
            try:
                node.get_parameter(p.name)
            except ParameterUninitializedException:
                node.set_parameters([as_ros(p, [])])
        else:
            node.declare_parameter(p.name, as_ros(p, p.default).value, descriptor(p))
    return {p.name: p.coerce(node.get_parameter(p.name).value) for p in table}


def coerce_types(table: Mapping[str, Param]):
    """Return a pre-set-parameters callback that types incoming values by the table."""
    def callback(params: list[Parameter]) -> list[Parameter]:
        out = []
        for prm in params:
            spec = table.get(prm.name)
            if spec is not None:
                if spec.type is float and prm.type_ == Parameter.Type.INTEGER:
                    prm = as_ros(spec, float(prm.value))
                elif (spec.type is int and prm.type_ == Parameter.Type.DOUBLE
                      and float(prm.value).is_integer()):
                    prm = as_ros(spec, int(prm.value))
            out.append(prm)
        return out
    return callback


def check_set(table: Mapping[str, Param], params: list[Parameter]) -> dict[str, Any]:
    """
    Return the table's check of a parameter set: the coerced values of the table's entries.

    Names outside the table (rclpy's own) are left to rclpy. Raises :class:`ParameterError`.
    """
    return {p.name: table[p.name].check(p.value) for p in params if p.name in table}


class UnknownParameter(ParameterNotDeclaredException):
    """A set names a parameter the node does not have; the reason names it."""

    def __init__(self, names: list[str], node: str):
        Exception.__init__(self, f'{", ".join(names)}: unknown parameter of {node}')


class NamesUnknownParameters:
    """
    Mixed into a node before ``Node``.

    A set of an undeclared name is refused with a reason that names it (rclpy's own check consumes
    its generator first and reports ``[]``).
    """

    def _check_undeclared_parameters(self, parameter_list):
        unknown = [p.name for p in parameter_list if p.name not in self._parameters]
        if unknown and not self._allow_undeclared_parameters:
            raise UnknownParameter(unknown, self.get_fully_qualified_name())
        super()._check_undeclared_parameters(parameter_list)
