# The exothermic CSTR (pc-gym / APMonitor parameters), time in minutes: states Ca
# [mol/L] and T [K], input the coolant temperature Tc [K]; Ca is tracked, T measured.
# Copy this file for a process of your own: point rhs at your torch function
# f(x, u) -> dx/dt and list its parameters beside _target_.
defaults:
  - ode_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.ode.ODESpec
rhs:                        # dx/dt = f(x, u), batched in torch, its parameters below
  _target_: procrl_runtime.cstr.cstr
  _partial_: true
  q: 100.0                  # feed flow [L/min]
  volume: 100.0             # [L]
  rho: 1000.0               # density [g/L]
  heat_capacity: 0.239      # [J/(g K)]
  reaction_heat: -5.0e4     # ΔH [J/mol]
  activation_temperature: 8750.0  # EA/R [K]
  k0: 7.2e10                # [1/min]
  ua: 5.0e4                 # [J/(min K)]
  feed_temperature: 350.0   # Ti [K]
  feed_concentration: 1.0   # Caf [mol/L]
states: [Ca, T]             # the state x, in the order rhs takes it
x0: [0.88, 324.5]           # the guess for the start's steady state (the low-temperature branch)
u0: [300.0]                 # the input at the start [K]
start: steady               # every episode at the steady state of u0 (or given: at x0)
inputs: [Tc]
u_min: [295.0]              # actuator limits per input [K]
u_max: [302.0]
measured: [Ca, T]           # what the controller sees
tracked: [Ca]               # what has a set-point (setpoint.low/high in its unit)
sample_time: 0.1            # [min]
substeps: 4                 # RK4 steps per sample
y_scale: [0.01]             # reward: one unit of tracking error [mol/L]
u_scale: [7.0]              # reward: one unit of input move, the Tc span [K]
loads:                      # the feed upsets it meets: parameter of rhs -> largest step (±)
  feed_temperature: 3.0     # [K]
  feed_concentration: 0.05  # [mol/L]
