
/* ---- row tables of the sparse solver ---- */
${row_tables}
/* ---- sparse Riccati / active-set QP: policies/nmpc/c/riccati.c ---- */
#define SP_TOL_P 1e-9                   /* primal feasibility tolerance */
#define SP_TOL_D 1e-9                   /* multiplier sign tolerance */
#define SP_MAX_IT 100
#define SP_STALL 3                      /* cap-1 PDAS passes without progress: go primal */
#define SP_PRIMAL_AFTER 40              /* PDAS passes per bound subproblem at most */
#define SP_SIGMA 1e5                    /* augmented-Lagrangian penalty of a held row */
#define SP_TOL_ROW 1e-9                 /* held rows: |violation| at convergence */
#define SP_MAX_OUTER 10                 /* multiplier updates per solve */

#ifdef SP_DEBUG
#include <stdio.h>
#define SP_TRACE(kind, idx, to, mag) \
    fprintf(stderr, "it %d %s %d -> %d (%.3g)\n", it, (kind) ? "row" : "u", idx, to, \
            (double)(mag))
#else
#define SP_TRACE(kind, idx, to, mag)
#endif
#define SP_DIRTY(k) do { if ((k) > kdirty) kdirty = (k); } while (0)
#define SP_RESTART() do { cap = NN * NU; stall = 0; last_changes = 1 << 30; primal = 0; \
                           single_release = 0; pdas = 0; } while (0)
/* row pieces: off, held at the lower / upper bound, violated below / above */
#define RS_OFF 0
#define RS_ELO 1
#define RS_EHI 2
#define RS_VLO 3
#define RS_VHI 4

/* work layout (doubles) */
#define SO_A    0
#define SO_B    (SO_A + NN * NX * NX)
#define SO_BV   (SO_B + NN * NX * NU)                 /* defects b_k */
#define SO_Q    (SO_BV + NN * NX)
#define SO_S    (SO_Q + (NN + 1) * NX * NX)
#define SO_R    (SO_S + NN * NU * NX)
#define SO_QV   (SO_R + NN * NU * NU)
#define SO_SV   (SO_QV + (NN + 1) * NX)
#define SO_CX   (SO_SV + NN * NU)
#define SO_CU   (SO_CX + NN * NCP * NX + NCN * NX)
#define SO_CV   (SO_CU + NN * NCP * NU)
#define SO_P    (SO_CV + NN * NCP + NCN + 1)
#define SO_RUU  (SO_P + (NN + 1) * NX * NX)
#define SO_SUX  (SO_RUU + NN * NU * NU)
#define SO_L    (SO_SUX + NN * NU * NX)
#define SO_K    (SO_L + NN * NU * NU)
#define SO_PV   (SO_K + NN * NU * NX)
#define SO_SU   (SO_PV + (NN + 1) * NX)
#define SO_KV   (SO_SU + NN * NU)
#define SO_GQ   (SO_KV + NN * NU)
#define SO_GR   (SO_GQ + (NN + 1) * NX)
#define SO_CF   (SO_GR + NN * NU)                      /* fixed values of du */
#define SO_DX   (SO_CF + NN * NU)
#define SO_DU   (SO_DX + (NN + 1) * NX)
#define SO_T    (SO_DU + NN * NU)                      /* scratch */
#define SO_T2   (SO_T + NX * NX)
#define SO_PU   (SO_T2 + NX * NX)                      /* primal-phase iterate */
#define SO_PX   (SO_PU + NN * NU)
#define SO_MISC (SO_PX + (NN + 1) * NX)                        /* [lm, factorised flag] */
#define SO_W    (SO_MISC + 4)
#define SP_WORK_SIZE (SO_W + SZ_W + 16)
#define P_LM (w[SO_MISC])

long nmpc_sp_work_size(void) { return (long)SP_WORK_SIZE; }

/* multiplier estimate of the upper (hi = 1, >= 0) or lower (<= 0) side of a row */
static inline double sp_yside(double y, int hi)
{
    return hi ? (y > 0.0 ? y : 0.0) : (y < 0.0 ? y : 0.0);
}

/* row r: stage, normal and value pointers */
static inline int sp_row_ld(int k) { return k < NN ? NCP : NCN; }
static inline const double *sp_cx(const double *w, int r)
{
    const int k = ROW_STAGE[r];
    return w + SO_CX + k * NCP * NX + ROW_LOCAL[r];     /* stride sp_row_ld(k) */
}
static inline double sp_row_value(const double *w, int r, const double *dx, const double *du)
{
    const int k = ROW_STAGE[r], ld = sp_row_ld(k);
    const double *cx = sp_cx(w, r);
    double c = w[SO_CV + k * NCP + ROW_LOCAL[r]];
    const double *xk = dx + k * NX;
    for (int j = 0; j < NX; ++j) c += cx[j * ld] * xk[j];
    if (k < NN) {
        const double *cu = w + SO_CU + k * NCP * NU + ROW_LOCAL[r];
        const double *uk = du + k * NU;
        for (int j = 0; j < NU; ++j) c += cu[j * NCP] * uk[j];
    }
    return c;
}

/* add coef * [cx; cu] of row r to the stage gradients */
static inline void sp_row_grad(const double *w, int r, double coef, double *gq, double *gr)
{
    const int k = ROW_STAGE[r], ld = sp_row_ld(k);
    const double *cx = sp_cx(w, r);
    double *q = gq + k * NX;
    for (int j = 0; j < NX; ++j) q[j] += coef * cx[j * ld];
    if (k < NN) {
        const double *cu = w + SO_CU + k * NCP * NU + ROW_LOCAL[r];
        double *g = gr + k * NU;
        for (int j = 0; j < NU; ++j) g[j] += coef * cu[j * NCP];
    }
}

/* in-place Cholesky (lower) of the NU x NU matrix a with the fixed components of
   mask replaced by identity rows/columns. A pivot lost to rounding (below 1e-12 of its
   diagonal, as the Riccati products of stiff held rows and tiny control weights can
   give) is raised to that level; 0 if a pivot is not a number or the diagonal is not
   positive */
static int sp_chol_masked(const double *a, const int *st, double *l)
{
    for (int j = 0; j < NU; ++j)
        for (int i = 0; i < NU; ++i)
            l[i + j * NU] = (st[i] || st[j]) ? (i == j ? 1.0 : 0.0) : a[i + j * NU];
    for (int j = 0; j < NU; ++j) {
        const double djj = l[j + j * NU];
        double d = djj;
        for (int p = 0; p < j; ++p) d -= l[j + p * NU] * l[j + p * NU];
        if (!(djj > 0.0) || d != d) return 0;
        if (d < 1e-12 * djj) d = 1e-12 * djj;
        d = sqrt(d);
        l[j + j * NU] = d;
        for (int i = j + 1; i < NU; ++i) {
            double s = l[i + j * NU];
            for (int p = 0; p < j; ++p) s -= l[i + p * NU] * l[j + p * NU];
            l[i + j * NU] = s / d;
        }
    }
    return 1;
}

/* x := -(L L')^{-1} x for a vector of length NU */
static inline void sp_chol_solve_neg(const double *l, double *x)
{
    for (int i = 0; i < NU; ++i) {
        double s = x[i];
        for (int p = 0; p < i; ++p) s -= l[i + p * NU] * x[p];
        x[i] = s / l[i + i * NU];
    }
    for (int i = NU - 1; i >= 0; --i) {
        double s = x[i];
        for (int p = i + 1; p < NU; ++p) s -= l[p + i * NU] * x[p];
        x[i] = s / l[i + i * NU];
    }
    for (int i = 0; i < NU; ++i) x[i] = -x[i];
}

/* backward Riccati factorisation of stages kfrom..0 (kfrom = NN: all, with P_N) for
   the fixed components (state[0..NN*NU)) and the rows' pieces (held: SIGMA n n',
   violated: ETA n n'); returns 0 if a reduced R is not positive definite */
static int sp_factor(double *w, const int *state, int kfrom)
{
    const int *rs = state + NN * NU;
    double *T = w + SO_T;
    double *P = w + SO_P;
    /* P_N = Q_N + the terminal rows' penalty Hessians */
    if (kfrom >= NN) memcpy(P + NN * NX * NX, w + SO_Q + NN * NX * NX, sizeof(double) * NX * NX);
    for (int r = STAGE_ROW0[NN]; r < STAGE_ROW0[NN + 1] && kfrom >= NN; ++r) {
        if (rs[r] == RS_OFF) continue;
        const double h = rs[r] >= RS_VLO ? SLACK_HESSIAN : SP_SIGMA;
        const double *cx = sp_cx(w, r);
        const int ld = NCN;
        for (int j = 0; j < NX; ++j)
            for (int i = 0; i < NX; ++i)
                P[NN * NX * NX + i + j * NX] += h * cx[i * ld] * cx[j * ld];
    }
    for (int k = (kfrom < NN ? kfrom : NN - 1); k >= 0; --k) {
        const double *A = w + SO_A + k * NX * NX, *B = w + SO_B + k * NX * NU;
        const double *Pn = P + (k + 1) * NX * NX;
        double *Ruu = w + SO_RUU + k * NU * NU, *Sux = w + SO_SUX + k * NU * NX;
        double *L = w + SO_L + k * NU * NU, *K = w + SO_K + k * NU * NX;
        double *Pk = P + k * NX * NX;
        double *PB = w + SO_T2;
        const int *us = state + k * NU;
        /* Hessian blocks with the rows' penalties and the LM term */
        memcpy(Ruu, w + SO_R + k * NU * NU, sizeof(double) * NU * NU);
        for (int i = 0; i < NU; ++i) Ruu[i + i * NU] += P_LM;
        memcpy(Sux, w + SO_S + k * NU * NX, sizeof(double) * NU * NX);
        if (k > 0) memcpy(Pk, w + SO_Q + k * NX * NX, sizeof(double) * NX * NX);
        for (int r = STAGE_ROW0[k]; r < STAGE_ROW0[k + 1]; ++r) {
            if (rs[r] == RS_OFF) continue;
            const double h = rs[r] >= RS_VLO ? SLACK_HESSIAN : SP_SIGMA;
            const double *cx = sp_cx(w, r);
            const double *cu = w + SO_CU + k * NCP * NU + ROW_LOCAL[r];
            for (int j = 0; j < NU; ++j) {
                for (int i = 0; i < NU; ++i)
                    Ruu[i + j * NU] += h * cu[i * NCP] * cu[j * NCP];
                for (int i = 0; i < NX; ++i)
                    Sux[j + i * NU] += h * cu[j * NCP] * cx[i * NCP];
            }
            if (k > 0)
                for (int j = 0; j < NX; ++j)
                    for (int i = 0; i < NX; ++i)
                        Pk[i + j * NX] += h * cx[i * NCP] * cx[j * NCP];
        }
        /* PA = P_{k+1} A, Qxx = Q + A' P A, PB, Ruu += B' P B, Sux += B' P A */
        gemm_d_a(NX, Pn, NX, A, T, NX);
        if (k > 0) gemm_a_tn(NX, A, T, NX, Pk, NX);
        gemm_nn(NX, NU, NX, Pn, NX, B, NX, PB, NX, 0);
        gemm_tn(NU, NU, NX, B, NX, PB, NX, Ruu, NU, 1);
        gemm_tn(NU, NX, NX, B, NX, T, NX, Sux, NU, 1);
        if (!sp_chol_masked(Ruu, us, L)) return 0;
        /* K = -R_FF^{-1} S_F (fixed rows 0); P_k = Qxx + Sux' K */
        for (int c = 0; c < NX; ++c) {
            double *kc = K + c * NU;
            for (int i = 0; i < NU; ++i) kc[i] = us[i] ? 0.0 : Sux[i + c * NU];
            sp_chol_solve_neg(L, kc);
            for (int i = 0; i < NU; ++i) if (us[i]) kc[i] = 0.0;
        }
        if (k > 0) {
            gemm_tn(NX, NX, NU, Sux, NU, K, NU, Pk, NX, 1);
            for (int j = 0; j < NX; ++j)
                for (int i = j + 1; i < NX; ++i) {
                    const double s = 0.5 * (Pk[i + j * NX] + Pk[j + i * NX]);
                    Pk[i + j * NX] = Pk[j + i * NX] = s;
                }
        }
    }
    return 1;
}

/* the states dx (N+1 stages) that the controls du give from dx_0 = e0 along the
   linearised dynamics dx_{k+1} = A_k dx_k + B_k du_k + b_k */
static void sp_simulate(const double *w, const double *e0, const double *du, double *dx)
{
    for (int i = 0; i < NX; ++i) dx[i] = e0[i];
    for (int k = 0; k < NN; ++k) {
        double *xn = dx + (k + 1) * NX;
        for (int i = 0; i < NX; ++i) xn[i] = w[SO_BV + k * NX + i];
        gemm_a_nn(1, w + SO_A + k * NX * NX, dx + k * NX, NX, xn, NX, 1);
        gemm_nn(NX, 1, NU, w + SO_B + k * NX * NU, NX, du + k * NU, NU, xn, NX, 1);
    }
}

/* linear pass for the current factorisation: stage gradients gq/gr, defects bv,
   fixed values cf of the fixed components, initial state x0; writes dx, du (and the
   reduced control gradients su used for the multipliers) */
static void sp_solve_lin(double *w, const int *state, const double *gq, const double *gr,
                         const double *bv, const double *cf, const double *x0, double *dx,
                         double *du)
{
    const double *P = w + SO_P;
    double *pv = w + SO_PV, *su = w + SO_SU, *kv = w + SO_KV, *t = w + SO_T;
    for (int i = 0; i < NX; ++i) pv[NN * NX + i] = gq[NN * NX + i];
    for (int k = NN - 1; k >= 0; --k) {
        const double *A = w + SO_A + k * NX * NX, *B = w + SO_B + k * NX * NU;
        const double *Ruu = w + SO_RUU + k * NU * NU, *Sux = w + SO_SUX + k * NU * NX;
        const int *us = state + k * NU;
        double *suk = su + k * NU, *kvk = kv + k * NU, *pk = pv + k * NX;
        /* t = P_{k+1} b_k + p_{k+1} */
        for (int i = 0; i < NX; ++i) t[i] = pv[(k + 1) * NX + i];
        gemm_nn(NX, 1, NX, P + (k + 1) * NX * NX, NX, bv + k * NX, NX, t, NX, 1);
        for (int i = 0; i < NU; ++i) suk[i] = gr[k * NU + i];
        gemm_tn(NU, 1, NX, B, NX, t, NX, suk, NU, 1);
        /* kv = -R_FF^{-1} (su_F + R_FC c_C), kv_C = c_C */
        for (int i = 0; i < NU; ++i) {
            if (us[i]) { kvk[i] = -cf[k * NU + i]; continue; }
            double s = suk[i];
            for (int j = 0; j < NU; ++j) if (us[j]) s += Ruu[i + j * NU] * cf[k * NU + j];
            kvk[i] = s;
        }
        sp_chol_solve_neg(w + SO_L + k * NU * NU, kvk);
        for (int i = 0; i < NU; ++i) if (us[i]) kvk[i] = cf[k * NU + i];
        if (k > 0) {
            /* p_k = q_k + A' t + Sux' kv */
            for (int i = 0; i < NX; ++i) pk[i] = gq[k * NX + i];
            gemm_a_tn(1, A, t, NX, pk, NX);
            gemm_tn(NX, 1, NU, Sux, NU, kvk, NU, pk, NX, 1);
        }
    }
    for (int i = 0; i < NX; ++i) dx[i] = x0[i];
    for (int k = 0; k < NN; ++k) {
        const double *A = w + SO_A + k * NX * NX, *B = w + SO_B + k * NX * NU;
        double *uk = du + k * NU, *xn = dx + (k + 1) * NX;
        for (int i = 0; i < NU; ++i) uk[i] = kv[k * NU + i];
        gemm_nn(NU, 1, NX, w + SO_K + k * NU * NX, NU, dx + k * NX, NX, uk, NU, 1);
        for (int i = 0; i < NX; ++i) xn[i] = bv[k * NX + i];
        gemm_a_nn(1, A, dx + k * NX, NX, xn, NX, 1);
        gemm_nn(NX, 1, NU, B, NX, uk, NU, xn, NX, 1);
    }
}

int nmpc_sp_prep(const double *X, const double *U, const double *P, double *lbu, double *ubu,
                 const int *state, double *work)
{
    double *w = work;
    w[SO_MISC] = P[LM_INDEX];
    const int flag = nmpc_eval_stages(X, U, P, w + SO_A, w + SO_B, w + SO_BV, w + SO_Q,
                                      w + SO_S, w + SO_R, w + SO_QV, w + SO_SV, w + SO_CX,
                                      w + SO_CU, w + SO_CV, w + SO_W);
    for (int k = 0; k < NN; ++k) {
        double *b = w + SO_BV + k * NX;  /* defect: RK4(X_k, U_k) - X_{k+1} */
        for (int i = 0; i < NX; ++i) b[i] -= X[(k + 1) * NX + i];
        for (int i = 0; i < NU; ++i) {
            lbu[k * NU + i] = U_LO[i] - U[k * NU + i];
            ubu[k * NU + i] = U_HI[i] - U[k * NU + i];
        }
    }
    if (flag) return -1;
    /* factorise with the previous active set; a failure is retried in the feedback */
    w[SO_MISC + 1] = sp_factor(w, state, NN) ? 1.0 : 0.0;
    return 0;
}

int nmpc_sp_solve(const double *xmeas, const double *X, const double *lbu, const double *ubu,
                  int *state, double *y, double *dz, double *dX, double *work, int *info)
{
    double *w = work;
    double *dx = w + SO_DX, *du = w + SO_DU, *gq = w + SO_GQ, *gr = w + SO_GR;
    double *cf = w + SO_CF, *pu = w + SO_PU, *px = w + SO_PX;
    int *us = state, *rs = state + NN * NU;
    /* highest stage whose factorisation is stale (-1: none); a change at stage k
       only refactorises stages k..0 */
    int kdirty = w[SO_MISC + 1] > 0.5 ? -1 : NN;
    int it = 0, status = 1, nfact = 0, primal = 0, outer = 0;
    int stall = 0, last_changes = 1 << 30, pdas = 0;
    int frozen[NN * NU], relmark[NN * NU], prop[NN * NU], single_release = 0;
    int cap = NN * NU;
    double pmag[NN * NU];
    for (int j = 0; j < NN * NU; ++j) prop[j] = -1;
    double e0[NX];
    memset(frozen, 0, sizeof(frozen));
    memset(relmark, 0, sizeof(relmark));
    for (int i = 0; i < NX; ++i) e0[i] = xmeas[i] - X[i];
    for (it = 1; it <= SP_MAX_IT; ++it) {
        if (kdirty >= 0) {
            ++nfact;
            if (!sp_factor(w, state, kdirty)) { status = 2; break; }
            kdirty = -1;
        }
        /* gradients of the row penalties at the linearisation point */
        memcpy(gq, w + SO_QV, sizeof(double) * (NN + 1) * NX);
        memcpy(gr, w + SO_SV, sizeof(double) * NN * NU);
        for (int r = 0; r < NR; ++r) {
            const int s = rs[r];
            if (s == RS_OFF) continue;
            const int hi_side = s == RS_EHI || s == RS_VHI;
            const double bnd = hi_side ? ROW_HI[r] : ROW_LO[r];
            const double cv = w[SO_CV + ROW_STAGE[r] * NCP + ROW_LOCAL[r]];
            const double coef = s >= RS_VLO
                ? (hi_side ? SLACK_PENALTY : -SLACK_PENALTY) + SLACK_HESSIAN * (cv - bnd)
                : sp_yside(y[r], hi_side) + SP_SIGMA * (cv - bnd);
            sp_row_grad(w, r, coef, gq, gr);
        }
        for (int i = 0; i < NN * NU; ++i)
            cf[i] = us[i] == 1 ? lbu[i] : (us[i] == 2 ? ubu[i] : 0.0);
        sp_solve_lin(w, state, gq, gr, w + SO_BV, cf, e0, dx, du);

        /* ---- bounds: primal-dual active set (bulk changes); when the number of
           changes stops falling (cycling), a primal active-set method (feasible
           iterates, ratio test, one change per pass; it cannot cycle) ---------- */
        if (!primal && (stall >= SP_STALL || ++pdas > SP_PRIMAL_AFTER)) {
            primal = 1;
            for (int j = 0; j < NN * NU; ++j) {
                double v = du[j];
                us[j] = 0;
                if (v <= lbu[j]) { v = lbu[j]; us[j] = 1; }
                else if (v >= ubu[j]) { v = ubu[j]; us[j] = 2; }
                pu[j] = v;
            }
            sp_simulate(w, e0, pu, px);
            kdirty = NN;
            continue;
        }
        if (primal) {
            double alpha = 1.0;
            int block = -1, bside = 0;
            for (int j = 0; j < NN * NU; ++j) {
                if (us[j]) continue;
                const double d = du[j] - pu[j];
                if (du[j] > ubu[j] + SP_TOL_P && d > 0.0) {
                    const double a = (ubu[j] - pu[j]) / d;
                    if (a < alpha) { alpha = a; block = j; bside = 2; }
                } else if (du[j] < lbu[j] - SP_TOL_P && d < 0.0) {
                    const double a = (lbu[j] - pu[j]) / d;
                    if (a < alpha) { alpha = a; block = j; bside = 1; }
                }
            }
            if (alpha < 0.0) alpha = 0.0;
            for (int j = 0; j < NN * NU; ++j) pu[j] += alpha * (du[j] - pu[j]);
            for (int i = 0; i < (NN + 1) * NX; ++i) px[i] += alpha * (dx[i] - px[i]);
            if (block >= 0) {
                SP_TRACE(0, block, bside + 10, alpha);
                if (relmark[block] == it - 1 && alpha <= 1e-12) {
                    /* a release undone at once: release one bound per pass from now
                       on; if even a single release is undone, keep that bound */
                    if (single_release) frozen[block] = 1;
                    single_release = 1;
                }
                us[block] = bside;
                pu[block] = bside == 2 ? ubu[block] : lbu[block];
                SP_DIRTY(block / NU);
                continue;
            }
        }
        int changes = 0, worst_idx = -1, nprop = 0;
        double worst = 0.0;
        for (int k = 0; k < NN; ++k) {
            /* gradient of the Lagrangian w.r.t. du_k: Ruu du + Sux dx + su */
            double g[NU];
            const double *Ruu = w + SO_RUU + k * NU * NU, *Sux = w + SO_SUX + k * NU * NX;
            for (int i = 0; i < NU; ++i) g[i] = w[SO_SU + k * NU + i];
            gemm_nn(NU, 1, NU, Ruu, NU, du + k * NU, NU, g, NU, 1);
            gemm_nn(NU, 1, NX, Sux, NU, dx + k * NX, NX, g, NU, 1);
            for (int i = 0; i < NU; ++i) {
                const int j = k * NU + i, s = us[j];
                const double v = du[j];
                int to = s;
                double mag = 0.0;
                if (s == 0) {
                    if (v < lbu[j] - SP_TOL_P) { to = 1; mag = lbu[j] - v; }
                    else if (v > ubu[j] + SP_TOL_P) { to = 2; mag = v - ubu[j]; }
                } else if (!frozen[j]
                           && ((s == 1 && g[i] < -SP_TOL_D) || (s == 2 && g[i] > SP_TOL_D))) {
                    to = 0;
                    mag = fabs(g[i]);
                }
                if (to == s) continue;
                if (primal) {  /* only releases reach here (additions are ratio-tested) */
                    if (single_release) {
                        if (mag > worst) { worst = mag; worst_idx = j; }
                    } else {
                        SP_TRACE(0, j, 0, mag);
                        us[j] = 0;
                        relmark[j] = it;
                        SP_DIRTY(k);
                        ++changes;
                    }
                } else {
                    prop[j] = to;
                    pmag[j] = mag;
                    ++nprop;
                }
            }
        }
        if (!primal && nprop) {
            /* damped PDAS: at most `cap` additions and `cap` releases per pass, the
               largest first (cap halves whenever the number of changes stops falling) */
            double thr_add = 0.0, thr_drop = 0.0;
            if (nprop > cap) {
                /* thresholds: the cap-th largest magnitude of each kind */
                for (int kind = 0; kind < 2; ++kind) {
                    double lo = 0.0, hi = 0.0;
                    int cnt = 0;
                    for (int j = 0; j < NN * NU; ++j)
                        if (prop[j] >= 0 && ((prop[j] != 0) == (kind == 0))) {
                            if (pmag[j] > hi) hi = pmag[j];
                            ++cnt;
                        }
                    if (cnt > cap) {  /* bisection on the threshold */
                        for (int b = 0; b < 60; ++b) {
                            const double mid = 0.5 * (lo + hi);
                            int c = 0;
                            for (int j = 0; j < NN * NU; ++j)
                                if (prop[j] >= 0 && ((prop[j] != 0) == (kind == 0))
                                    && pmag[j] > mid)
                                    ++c;
                            if (c > cap) lo = mid; else hi = mid;
                        }
                        if (kind == 0) thr_add = lo; else thr_drop = lo;
                    }
                }
            }
            for (int j = 0; j < NN * NU; ++j) {
                const int to = prop[j];
                if (to < 0) continue;
                prop[j] = -1;
                const double thr = to ? thr_add : thr_drop;
                if (thr > 0.0 && pmag[j] <= thr) continue;
                SP_TRACE(0, j, to, pmag[j]);
                us[j] = to;
                SP_DIRTY(j / NU);
                ++changes;
            }
        }
        if (primal && single_release && worst_idx >= 0) {
            SP_TRACE(0, worst_idx, 0, worst);
            us[worst_idx] = 0;
            relmark[worst_idx] = it;
            SP_DIRTY(worst_idx / NU);
            changes = 1;
        }
        if (changes) {
            if (!primal) {
                if (nprop >= last_changes) {  /* not converging: damp */
                    if (cap > 1) cap = (changes < cap ? changes : cap) / 2 > 1
                                       ? (changes < cap ? changes : cap) / 2 : 1;
                    else ++stall;
                }
                last_changes = nprop;
            }
            continue;
        }

        /* ---- rows (once the bounds have settled): penalty piece of each row for
           the current multiplier estimate y; a change of piece refactorises ---- */
        int rchanges = 0;
        for (int r = 0; r < NR; ++r) {
            const int s = rs[r];
            const double c = sp_row_value(w, r, dx, du);
            const double lhi = sp_yside(y[r], 1) + SP_SIGMA * (c - ROW_HI[r]);
            const double llo = sp_yside(y[r], 0) + SP_SIGMA * (c - ROW_LO[r]);
            /* pieces change one at a time: off <-> held <-> violated */
            int to = RS_OFF;
            if (lhi > 0.0) to = (lhi > SLACK_PENALTY && s >= RS_EHI) ? RS_VHI : RS_EHI;
            else if (llo < 0.0)
                to = (llo < -SLACK_PENALTY && (s == RS_ELO || s == RS_VLO)) ? RS_VLO : RS_ELO;
            if (s == RS_VHI && to == RS_OFF) to = RS_EHI;
            if (s == RS_VLO && to == RS_OFF) to = RS_ELO;
            if (to != s) {
                SP_TRACE(1, r, to, c);
                rs[r] = to;
                SP_DIRTY(ROW_STAGE[r]);
                ++rchanges;
            }
        }
        if (rchanges) {  /* a new bound subproblem: undamped PDAS again */
            SP_RESTART();
            continue;
        }

        /* ---- multiplier update of the held rows (augmented Lagrangian) --------- */
        double err = 0.0;
        for (int r = 0; r < NR; ++r) {
            const int s = rs[r];
            if (s == RS_EHI || s == RS_ELO) {
                const double c = sp_row_value(w, r, dx, du);
                const double bnd = s == RS_EHI ? ROW_HI[r] : ROW_LO[r];
                double l = sp_yside(y[r], s == RS_EHI) + SP_SIGMA * (c - bnd);
                if (s == RS_EHI) l = l < 0.0 ? 0.0 : (l > SLACK_PENALTY ? SLACK_PENALTY : l);
                else l = l > 0.0 ? 0.0 : (l < -SLACK_PENALTY ? -SLACK_PENALTY : l);
                const double dv = fabs(c - bnd);
                if (dv > err) err = dv;
                y[r] = l;
            } else if (s == RS_OFF) {
                y[r] = 0.0;
            } else {
                y[r] = s == RS_VHI ? SLACK_PENALTY : -SLACK_PENALTY;
            }
        }
        ++outer;
        SP_RESTART();
        if (err <= SP_TOL_ROW || outer >= SP_MAX_OUTER) { status = 0; break; }
    }
    if (it > SP_MAX_IT) it = SP_MAX_IT;
    if (primal) {  /* the last bound-feasible iterate */
        memcpy(du, pu, sizeof(double) * NN * NU);
        memcpy(dx, px, sizeof(double) * (NN + 1) * NX);
    } else if (status == 1) {
        /* pass limit inside a primal-dual pass: its iterate may break the bounds (an
           active set that has not settled); apply its projection onto the bounds and
           the states it gives, so the step is bound-feasible and dynamically consistent */
        for (int j = 0; j < NN * NU; ++j)
            du[j] = du[j] < lbu[j] ? lbu[j] : (du[j] > ubu[j] ? ubu[j] : du[j]);
        sp_simulate(w, e0, du, dx);
    }
    /* outputs: dU, slack (largest violation) per group, dX (dX_0 = e0) */
    for (int i = 0; i < NN * NU; ++i) dz[i] = du[i];
    for (int g = 0; g < NS; ++g) dz[NN * NU + g] = 0.0;
    int held = 0;
    for (int r = 0; r < NR; ++r) {
        if (rs[r] != RS_OFF) ++held;
        const double c = sp_row_value(w, r, dx, du);
        if (GRP_HI[r] >= 0 && c - ROW_HI[r] > dz[NN * NU + GRP_HI[r]])
            dz[NN * NU + GRP_HI[r]] = c - ROW_HI[r];
        if (GRP_LO[r] >= 0 && ROW_LO[r] - c > dz[NN * NU + GRP_LO[r]])
            dz[NN * NU + GRP_LO[r]] = ROW_LO[r] - c;
    }
    memcpy(dX, dx, sizeof(double) * (NN + 1) * NX);
    info[0] = it;
    info[1] = held;
    info[2] = nfact;
    return status;
}

/* forget the factorisation (after the active set was changed from outside) */
void nmpc_sp_invalidate(double *work) { work[SO_MISC + 1] = 0.0; }

/* X += dX, U += dU */
void nmpc_sp_apply(const double *dz, const double *dX, double *X, double *U)
{
    for (int i = 0; i < (NN + 1) * NX; ++i) X[i] += dX[i];
    for (int i = 0; i < NN * NU; ++i) U[i] += dz[i];
}
