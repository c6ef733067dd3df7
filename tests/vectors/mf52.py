#!/usr/bin/env python3
"""Independent reference for the lateral MF 5.2 force (paper Eq. 2-16), written from the
paper's equations without looking at the Rust code. Writes mf52.csv beside this file:
one row per (alpha, mu, fz, gamma) with the force.

Run: python3 tests/vectors/mf52.py   (standard library only)
"""
import csv
import math
import os

# Table 4, read as in shared/notes/paper-notes.md.
P = dict(
    fz0=4100.0, p_cy1=1.29, p_dy1=-0.9, p_dy2=0.18, p_dy3=-4.5,
    p_ey1=-1.07, p_ey2=0.68, p_ey3=-0.63, p_ey4=-12.35,
    p_ky1=-12.95, p_ky2=1.72, p_ky3=0.22,
    p_hy1=0.0035, p_hy2=-0.003, p_hy3=0.045,
    p_vy1=0.045, p_vy2=-0.03, p_vy3=-0.174, p_vy4=-0.45,
    lambda_cy=2.0, lambda_ey=1.0, lambda_fz0=1.0, lambda_ky=1.0,
    lambda_hy=0.0, lambda_vy=0.0, lambda_gamma_y=1.0,
    zeta_0=1.0, zeta_2=1.0, zeta_3=1.0, zeta_4=1.0,
)


def sgn(x):
    return 1.0 if x >= 0 else -1.0


def fy(alpha, mu, fz, gamma, p):
    fz0 = p["fz0"] * p["lambda_fz0"]
    dfz = (fz - fz0) / fz0                                            # Eq. 16
    gy = gamma * p["lambda_gamma_y"]                                  # Eq. 5
    shy = ((p["p_hy1"] + p["p_hy2"] * dfz) * p["lambda_hy"]
           + p["p_hy3"] * gy * p["zeta_0"] + p["zeta_4"] - 1.0)       # Eq. 13
    ay = alpha + shy                                                  # Eq. 4
    cy = p["p_cy1"] * p["lambda_cy"]                                  # Eq. 6
    muy = (p["p_dy1"] + p["p_dy2"] * dfz) * (1 - p["p_dy3"] * gy * gy) * mu   # Eq. 8
    dy = muy * fz * p["zeta_2"]                                       # Eq. 7
    ey = ((p["p_ey1"] + p["p_ey2"] * dfz)
          * (1 - (p["p_ey3"] + p["p_ey4"] * gy) * sgn(ay)) * p["lambda_ey"])  # Eq. 9
    ey = min(ey, 1.0)
    ky0 = (p["p_ky1"] * p["fz0"]
           * math.sin(2 * math.atan(fz / (p["p_ky2"] * p["fz0"] * p["lambda_fz0"])))
           * p["lambda_fz0"] * p["lambda_ky"])                        # Eq. 10
    ky = ky0 * (1 - p["p_ky3"] * abs(gy)) * p["zeta_3"]               # Eq. 11
    by = ky / (cy * dy)                                               # Eq. 12
    svy = fz * ((p["p_vy1"] + p["p_vy2"] * dfz) * p["lambda_vy"]
                + (p["p_vy3"] + p["p_vy4"] * dfz) * gy) * mu * p["zeta_4"]  # Eq. 14
    x = by * ay
    return dy * math.sin(cy * math.atan(x - ey * (x - math.atan(x)))) + svy   # Eq. 3


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    rows = []
    # The paper's parameters, and a variant that switches on every term Table 4 zeroes
    # (λ_Hy, λ_Vy, camber) so the shifts are checked too.
    variants = [("paper", P), ("shifted", dict(P, lambda_hy=1.0, lambda_vy=1.0))]
    for name, p in variants:
        for gamma in ([0.0] if name == "paper" else [0.0, 0.03]):
            for fz in [1500.0, 3000.0, 4100.0, 6000.0]:
                for mu in [0.1, 0.4, 0.8, 1.1]:
                    for deg in [-12, -8, -5, -3, -2, -1, -0.3, 0.3, 1, 2, 3, 5, 8, 12]:
                        a = math.radians(deg)
                        rows.append([name, repr(a), mu, fz, gamma, repr(fy(a, mu, fz, gamma, p))])
    with open(os.path.join(here, "mf52.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "alpha", "mu", "fz", "inclination", "fy"])
        w.writerows(rows)
    print(f"wrote {len(rows)} vectors")


if __name__ == "__main__":
    main()
