# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
"""A and B refitted together on the multi-step output error (C_ls and z_0 held; L-BFGS from the learned
A, B over the read-out's training windows): does a joint refit restore the steering gain?"""

import harness as H
import numpy as np
import torch

from ddk.readout import training_windows

torch.set_num_threads(1)
st, refs = H.setup()
net, norm = st.model, st.normalisation
C, d, _ = st.readout(30)
Sn, Un = training_windows(norm, st.readout_data, 30, 2000, 0)
z0 = torch.tensor(np.asarray(net.encode(Sn[:, :1]), float))
U, Y = torch.tensor(Un), torch.tensor(Sn)
Ct, dt = torch.tensor(C), torch.tensor(d)
A = torch.tensor(np.asarray(net.A, float), requires_grad=True)
B = torch.tensor(np.asarray(net.B, float), requires_grad=True)


def loss():
    z, e = z0, 0.0
    for i in range(30):
        z = z @ A.T + U[:, i] @ B.T
        e = e + ((z @ Ct.T + dt - Y[:, i + 1]) ** 2).mean()
    return e / 30


print("loss learned", float(loss()))
opt = torch.optim.LBFGS([A, B], max_iter=200, line_search_fn="strong_wolfe")


def closure():
    opt.zero_grad()
    v = loss()
    v.backward()
    return v


opt.step(closure)
print("loss refit", float(loss()), "max |eig|", np.abs(np.linalg.eigvals(A.detach().numpy())).max())
A1, B1 = A.detach().numpy(), B.detach().numpy()
for v0 in (10.0, 15.0, 20.0):
    p0, p1 = st.car.make_plant(), st.car.make_plant()
    p0.reset(0, 0, 0, v0), p1.reset(0, 0, 0, v0)
    za = zb = np.zeros(A1.shape[0])
    ua, ub = norm.normalise_control(np.array([0.0, 0.0])), norm.normalise_control(np.array([0.1, 0.0]))
    out = []
    for k in range(30):
        za, zb = A1 @ za + B1 @ ua, A1 @ zb + B1 @ ub
        pa, pb = p0.step(0.0, 0.0, 0.02), p1.step(0.1, 0.0, 0.02)
        out.append(((pb[5] - pa[5]) / 0.1, (C @ (zb - za))[5] * norm.state_scale[5] / 0.1))
    o = np.array(out)
    print(f"v={v0} yaw-rate per rad at step 10/30: car {o[9, 0]:.4f}/{o[29, 0]:.4f} joint multi-step refit {o[9, 1]:.4f}/{o[29, 1]:.4f}", flush=True)
