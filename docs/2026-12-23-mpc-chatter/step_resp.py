# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
import harness as H
import numpy as np

st, refs = H.setup()
C, d, _ = st.readout(30)
net, norm = st.model, st.normalisation
A, B = np.asarray(net.A), np.asarray(net.B)
plant = st.car.make_plant()
v0, du = 15.0, 0.5
s0 = plant.reset(0.0, 0.0, 0.0, v0)
# settle: hold steer 0, pedal that holds speed ~ small
u0 = np.array([0.0, 0.05])
for _ in range(50):
    s0 = plant.step(0.0, 0.05, 0.02)
s0 = np.array(s0)
s0[:3] = 0
z = np.asarray(net.encode(norm.normalise_state(s0)[None, None, :]))[0]
ys, yp = [], []
un = norm.normalise_control(u0 + [du, 0])
for k in range(30):
    z = A @ z + B @ un
    ys.append(norm.denormalise_state(C @ z + d))
    yp.append(plant.step(du, 0.05, 0.02))
ys, yp = np.array(ys), np.array(yp)
# model with the step's first-order lag 0.06 s on the steering
print("step  yaw_rate plant  model | vy plant model")
for k in [0, 1, 2, 3, 4, 5, 7, 10, 15, 20, 29]:
    print(f"{k + 1:3d}  {yp[k, 5] - s0[5]:+.5f} {ys[k, 5] - s0[5]:+.5f} | {yp[k, 4] - s0[4]:+.5f} {ys[k, 4] - s0[4]:+.5f}")
# the model's one-step response to du with z from the true state each step: the 'instant' gain
Bphys_r = (C @ B)[:, 0] * norm.state_scale / 1.0
print(
    "C B (normalised, per normalised steer) rows vy, r:",
    (C @ B)[4:, 0],
    " phys per rad steer:",
    (C @ B)[4:, 0] * norm.state_scale[4:] / norm.control_scale[0],
)
