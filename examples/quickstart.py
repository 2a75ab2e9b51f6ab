"""Quick start: steer a magnetic catheter tip with a uniform field (the README's example, verbatim).

A 5 cm soft rod, magnetised along its axis and clamped at x = 0, under gravity and a 20 mT field
in the x–z plane: (1) a static sweep of the tip height over the field angle, (2) the field angle
that puts the tip 20 mm above the clamp, by gradient descent (optax) through the equilibrium,
(3) the dynamic response when that field is switched on, drawn to ``quickstart.png`` in the
current folder.

    python examples/quickstart.py
"""

import jax; jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp, optax, matplotlib.pyplot as plt
import jaxbeam as jb

rod = jb.Rod.straight(0.05, 20, jb.CircularSection(1e-3), jb.Material(E=5e6, nu=0.5, rho=2000.0),
                      mu=1e5 * jnp.pi * 1e-6)                    # dipole per length M·A (A·m)
def scene(angle, B=0.02):                                        # field B (T) at `angle` from +x, towards +z
    b = B * jnp.array([jnp.cos(angle), 0.0, jnp.sin(angle)])
    return jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), field=jb.UniformField(b))

sweep = jb.static_sweep(jax.vmap(scene)(jnp.linspace(0.0, jnp.pi / 2, 7)))   # 1. static sweep
print(sweep.tip[:, 2])                                           # tip height against field angle

loss = lambda a: ((jb.solve_static(scene(a)).tip[2] - 0.02) / 0.05) ** 2   # 2. inverse design
step, opt, a = jb.jit(jax.value_and_grad(loss)), optax.sgd(2.0), jnp.array(0.5)   # angle (rad)
state = opt.init(a)
for i in range(20):
    value, g = step(a)
    updates, state = opt.update(g, state)
    a = optax.apply_updates(a, updates)

ts = jnp.linspace(0.0, 0.2, 21)                                  # 3. dynamics: switch the field on
sol = jb.simulate(scene(a), jb.ExplicitLGVI(dt=1e-5), t1=0.2, ts=ts)
for k in range(len(ts)):
    plt.plot(sol.states.phi[k, :, 0], sol.states.phi[k, :, 2], color=plt.cm.viridis(k / len(ts)))
plt.gca().set(xlabel="x (m)", ylabel="z (m)", aspect="equal")
plt.savefig("quickstart.png")
print(f"angle {float(jnp.degrees(a)):.1f} deg: static tip z = {float(jb.solve_static(scene(a)).tip[2]):.4f} m, "
      f"dynamic tip z at 0.2 s = {float(sol.tip[-1, 2]):.4f} m")
