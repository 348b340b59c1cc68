"""A PID as the user knows it (gains and a form) turned into its exact RST at a sample time.

``pid_rst(form, kp=…, ki=…, kd=…, tf=…, sample_time=dt, derivative_on=…)`` returns the RST
controller ``S(q⁻¹) u(t) = T(q⁻¹) r(t) − R(q⁻¹) y(t)`` (``controllers``/``poly`` convention,
Landau, 001_d05c7d16d2c69aac.txt, "Notations") that computes, from zero initial conditions, the
same ``u`` sample for sample as the form's own difference equation below. ``S`` is monic and
holds the integrator ``Δ = 1 − q⁻¹`` when ``ki ≠ 0``.

Notation, all forms: ``e(k) = r(k) − y(k)`` (the error the P and I terms act on) and ``e_d(k)``
the signal the D term differentiates: ``e_d = e`` (``derivative_on="error"``) or ``e_d = −y``
(``derivative_on="measurement"``: the reference is not differentiated, so ``T`` lacks the D
part while ``R`` keeps it). Zero initial conditions: ``I(−1) = D(−1) = 0``,
``e(−1) = e_d(−1) = 0`` (so the first sample has the derivative kick ``kd e_d(0)/dt`` where the
form has one, as a freshly reset controller does).

Forms (``FORMS``):

* ``control_toolbox`` — ``control_toolbox::Pid::compute_command`` of ros-controls/control_toolbox,
  file ``control_toolbox/src/pid.cpp`` (the PID of ros2_controllers' ``pid_controller``; read at
  master e274281 and jazzy 05de3c6), as on its master branch and on the jazzy branch with
  ``antiwindup_strategy`` ``none``,
  ``conditional_integration`` or ``back_calculation``: the derivative error is
  ``d_error_ = (error − p_error_last_)/dt_s`` with ``p_error_last_`` the previous error (0 after
  ``reset()``); the command is ``cmd_unsat_ = p_term + i_term_ + d_term`` with
  ``p_term = p_gain_·error``, ``d_term = d_gain_·d_error_``, and only *after* it is formed does
  the integral accumulate, ``i_term_ += dt_s·i_gain_·error``. So::

      u(k) = kp e(k) + I(k−1) + kd (e_d(k) − e_d(k−1))/dt
      I(k) = I(k−1) + ki dt e(k)

  ``R = kp Δ + ki dt q⁻¹ + (kd/dt) Δ²``, ``S = Δ``. That ``Pid`` has no derivative filter:
  ``tf`` must be 0.
* ``control_toolbox_legacy`` — the same file on the jazzy branch with
  ``antiwindup_strategy: legacy`` (the default of Jazzy's ``PidROS``): there the integral is
  accumulated *before* the command, ``i_term_ += i_gain_·dt_s·p_error_`` and then
  ``cmd_unsat_ = p_term + i_term_ + d_term``::

      I(k) = I(k−1) + ki dt e(k)
      u(k) = kp e(k) + I(k) + kd (e_d(k) − e_d(k−1))/dt

  This is ``controllers.PID`` with ``tf = 0`` (backward Euler; ``c = 0`` for the derivative on
  the measurement), whose ``to_rst`` gives the RST: ``R = kp Δ + ki dt + (kd/dt) Δ²``,
  ``S = Δ``. ``tf`` must be 0.
* ``parallel_tustin`` — ``u = kp e + ki/s e + kd s/(tf s + 1) e_d`` with the Tustin substitution
  ``s → (2/dt)(1 − q⁻¹)/(1 + q⁻¹)``::

      I(k) = I(k−1) + ki dt (e(k) + e(k−1))/2
      D(k) = [(2 tf − dt) D(k−1) + 2 kd (e_d(k) − e_d(k−1))] / (2 tf + dt)      (tf > 0)
      u(k) = kp e(k) + I(k) + D(k)

  With ``tf = 0`` the Tustin derivative ``(2 kd/dt) Δ/(1 + q⁻¹)`` would have its pole at
  ``z = −1`` (a mode that alternates in sign for ever), so the unfiltered derivative is the
  backward difference ``D(k) = kd (e_d(k) − e_d(k−1))/dt`` instead.
* ``ideal`` — ``u = kp (1 + 1/(ti s) + td s) e`` (derivative filtered by ``1/(tf s + 1)`` when
  ``tf > 0``), given by ``kp``, ``ti``, ``td``: the parallel gains ``ki = kp/ti``, ``kd = kp td``,
  then exactly ``parallel_tustin``. ``ti`` omitted (or ``inf``): no integral action.

The RST is the linear controller: it is the form's law while the output and integral clamps
(``u_clamp_*``, ``i_clamp_*``) are not active and ``|e|`` is above ``error_deadband``; with
control_toolbox ``dt`` is the measured period, here the nominal ``sample_time``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ParameterError
from .poly import RST, FloatArray, padd, pmul, trim

__all__ = ["DERIVATIVE_ON", "FORMS", "PidForm", "pid_rst"]

FORMS = ("control_toolbox", "control_toolbox_legacy", "parallel_tustin", "ideal")
DERIVATIVE_ON = ("error", "measurement")
#: the gains each form takes (others are refused, so a misspelt form is not silently ignored)
FORM_GAINS = {
    "control_toolbox": ("kp", "ki", "kd", "tf"),
    "control_toolbox_legacy": ("kp", "ki", "kd", "tf"),
    "parallel_tustin": ("kp", "ki", "kd", "tf"),
    "ideal": ("kp", "ti", "td", "tf"),
}
#: every gain some form takes (a node's ``pid.*`` parameters)
GAINS = tuple(dict.fromkeys(g for gains in FORM_GAINS.values() for g in gains))

_DELTA = np.array([1.0, -1.0])
_ONE = np.array([1.0])


def _finite(name: str, value: Any, *, lo: float | None = None, allow_inf: bool = False) -> float:
    if isinstance(value, bool | np.bool_):
        raise ParameterError(f"{name} must be a real number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a real number, got {value!r}") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    if lo is not None and not v >= lo:
        raise ParameterError(f"{name} must be >= {lo:g}, got {v!r}")
    return v


class PidForm:
    """A validated PID in one of ``FORMS``, in parallel gains ``kp``, ``ki``, ``kd``, ``tf``.

    ``PidForm.of(form, sample_time=dt, derivative_on=…, **gains)`` checks the gains the form
    takes (``FORM_GAINS``); ``to_rst()`` is the exact RST (module docstring). Raises
    ``ParameterError`` naming the bad input.
    """

    def __init__(
        self,
        form: str,
        kp: float,
        ki: float,
        kd: float,
        tf: float,
        sample_time: float,
        derivative_on: str,
    ) -> None:
        self.form = form
        self.kp, self.ki, self.kd, self.tf = kp, ki, kd, tf
        self.sample_time = sample_time
        self.derivative_on = derivative_on

    @classmethod
    def of(
        cls, form: str, *, sample_time: Any, derivative_on: str = "error", **gains: Any
    ) -> PidForm:
        if not isinstance(form, str) or form not in FORMS:
            raise ParameterError(f"form must be one of {', '.join(FORMS)}; got {form!r}")
        if derivative_on not in DERIVATIVE_ON:
            raise ParameterError(
                f"derivative_on must be one of {', '.join(DERIVATIVE_ON)}; got {derivative_on!r}"
            )
        dt = _finite("sample_time", sample_time)
        if not dt > 0.0:
            raise ParameterError(f"sample_time must be > 0, got {dt!r}")
        allowed = FORM_GAINS[form]
        unknown = sorted(set(gains) - set(allowed))
        if unknown:
            raise ParameterError(
                f"{', '.join(unknown)}: not a gain of form {form} (it takes {', '.join(allowed)})"
            )
        kp = _finite("kp", gains.get("kp", 0.0))
        tf = _finite("tf", gains.get("tf", 0.0), lo=0.0)
        if form.startswith("control_toolbox") and tf != 0.0:
            raise ParameterError(
                f"tf must be 0 for form {form} (control_toolbox's Pid has no derivative filter), "
                f"got {tf!r}"
            )
        if form == "ideal":
            ti = _finite("ti", gains.get("ti", math.inf), allow_inf=True)
            td = _finite("td", gains.get("td", 0.0), lo=0.0)
            if not ti > 0.0:
                raise ParameterError(f"ti must be > 0 (or inf: no integral action), got {ti!r}")
            if kp == 0.0:
                raise ParameterError(
                    "kp must be non-zero for form ideal (kp (1 + 1/(ti s) + td s))"
                )
            ki = 0.0 if math.isinf(ti) else kp / ti
            kd = kp * td
        else:
            ki = _finite("ki", gains.get("ki", 0.0))
            kd = _finite("kd", gains.get("kd", 0.0))
        if kp == 0.0 and ki == 0.0 and kd == 0.0:
            raise ParameterError("kp, ki and kd are all 0: the PID does nothing")
        if kp * ki < 0.0:
            raise ParameterError(f"kp and ki must have the same sign, got kp={kp!r}, ki={ki!r}")
        for name, v in (("ki dt", ki * dt), ("kd/dt", kd / dt)):
            if not math.isfinite(v):
                raise ParameterError(f"{name} overflows at sample_time {dt!r}: {v!r}")
        return cls(form, kp, ki, kd, tf, dt, derivative_on)

    def gains(self) -> dict[str, float]:
        """The parallel gains ``kp``, ``ki``, ``kd``, ``tf`` (``ideal``: converted)."""
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd, "tf": self.tf}

    def _parts(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(I_num, I_den, D_num, D_den)``: ``I = I_num/I_den e``, ``D = D_num/D_den e_d``."""
        dt = self.sample_time
        if self.ki == 0.0:
            i_num, i_den = np.zeros(1), _ONE
        elif self.form == "control_toolbox":  # I(k-1): ki dt q⁻¹/Δ
            i_num, i_den = np.array([0.0, self.ki * dt]), _DELTA
        else:  # Tustin: ki dt/2 (1 + q⁻¹)/Δ
            i_num, i_den = self.ki * dt / 2.0 * np.array([1.0, 1.0]), _DELTA
        if self.kd == 0.0:
            d_num, d_den = np.zeros(1), _ONE
        elif self.tf == 0.0:  # backward difference kd/dt Δ
            d_num, d_den = self.kd / dt * _DELTA, _ONE
        else:  # Tustin-filtered: 2 kd Δ / ((2tf + dt) − (2tf − dt) q⁻¹)
            den0 = 2.0 * self.tf + dt
            d_num = 2.0 * self.kd / den0 * _DELTA
            d_den = np.array([1.0, -(2.0 * self.tf - dt) / den0])
        return i_num, i_den, d_num, d_den

    def to_rst(self) -> RST:
        """The exact RST (module docstring), ``S`` monic with the integrator when ``ki ≠ 0``.

        ``control_toolbox_legacy`` is ``controllers.PID(tf=0)``'s own ``to_rst`` (one
        backward-Euler PID in the package); the others are, over ``S = I_den·D_den``,
        ``R = kp S + I_num D_den + D_num I_den`` and ``T = R`` (derivative on the error) or
        ``T = kp S + I_num D_den`` (on the measurement).
        """
        if self.form == "control_toolbox_legacy":
            from .controllers import PID

            c = 1.0 if self.derivative_on == "error" else 0.0
            pid = PID(kp=self.kp, ki=self.ki, kd=self.kd, tf=0.0,
                      sample_time=self.sample_time, c=c)  # fmt: skip
            rst = pid.to_rst()
            return RST.of(trim(rst.R), rst.S, trim(rst.T))
        i_num, i_den, d_num, d_den = self._parts()
        S = pmul(i_den, d_den)
        pi_part = padd(self.kp * S, pmul(i_num, d_den))
        d_part = pmul(d_num, i_den)
        R = trim(padd(pi_part, d_part))
        T = R.copy() if self.derivative_on == "error" else trim(pi_part)
        return RST.of(R, S, T)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able: ``{"R", "S", "T", "form", "sample_time", "derivative_on", "gains"}``."""
        return {
            **self.to_rst().as_dict(),
            "form": self.form,
            "sample_time": self.sample_time,
            "derivative_on": self.derivative_on,
            "gains": self.gains(),
        }


def pid_rst(form: str, *, sample_time: Any, derivative_on: str = "error", **gains: Any) -> RST:
    """The exact RST of the PID ``gains`` in ``form`` at ``sample_time`` (``PidForm``)."""
    return PidForm.of(form, sample_time=sample_time, derivative_on=derivative_on, **gains).to_rst()
