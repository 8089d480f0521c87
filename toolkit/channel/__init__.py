"""Networks as they are: delay models, packet loss, send schedules, timestamped packets.

One concept per module:

* :mod:`~toolkit.channel.delay` — constant, sinusoidal, tabulated or random delays;
* :mod:`~toolkit.channel.loss` — Bernoulli or Gilbert–Elliott packet loss;
* :mod:`~toolkit.channel.streams` — seeded random streams per edge and purpose;
* :mod:`~toolkit.channel.store` — the receiver: newest packet by send time;
* :mod:`~toolkit.channel.spec` — the scenario fields, parsed and validated;
* :mod:`~toolkit.channel.packets` — per-edge packet inputs of the observers,
  advanced by nothing, by ``e^{S T}`` or by their age ``e^{S (t - t_s)}``.

With an ideal channel everywhere (constant delay, no loss, a packet every step)
and no age-based compensation, the run keeps the interpolating
:class:`toolkit.sim.delay_line.DelayLine`, bit for bit as before.
"""
