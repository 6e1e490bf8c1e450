"""The hand-written C of the QP back ends, filled in for one formulation.

The C lives in template files shipped with the package (``c/condensing.c``: GEMM
helpers, the stage evaluations both back ends share and the condensing;
``c/riccati.c``: the Riccati / active-set QP; ``c/filters.c``: the applied command's
speed and ground filters, no placeholders). Their ``string.Template`` placeholders
take what depends on the problem: ``${problem}`` the dimensions (``#define``) and the
row bounds, control bounds and slack layout (constant arrays), ``${a_products}`` the
products with the dynamics Jacobian unrolled over its structural nonzeros, and
``${row_tables}`` the stage, local index and slack groups of every constraint row.
The result is appended to the CasADi-generated stage functions in one translation
unit (``codegen.compile_functions``, whose cache key hashes it).
"""

from __future__ import annotations

import math
from importlib import resources
from string import Template

from policies.nmpc.ocp import NU, Ocp


def _template(name: str) -> Template:
    return Template(resources.files(__package__).joinpath("c", name).read_text("utf-8"))


def c_array(name: str, ctype: str, values) -> str:
    """``static const ctype name[] = {...};`` (``INFINITY`` for infinite doubles)."""

    def fmt(v):
        if ctype == "int":
            return str(int(v))
        v = float(v)
        if math.isinf(v):
            return "INFINITY" if v > 0 else "(-INFINITY)"
        return repr(v)

    body = ", ".join(fmt(v) for v in values) if len(values) else "0"
    return f"static const {ctype} {name}[] = {{{body}}};\n"


def _a_products(a_range) -> str:
    """C products with the dynamics Jacobian A (NX x NX) that skip its structural
    zeros: column l of A is nonzero only in rows ``a_range[l]`` (identity blocks of
    the models). The loops over l are unrolled with constant row bounds so that gcc
    vectorises each one."""
    nn_terms, da_terms, tn_terms = [], [], []
    for col, (lo, hi) in enumerate(a_range):
        if hi < lo:
            continue
        nn_terms.append(
            f"        {{ const double blj = b[{col} + j * ldb];\n"
            f"          const double *al = a + {col} * NX;\n"
            f"          for (int i = {lo}; i <= {hi}; ++i) cj[i] += al[i] * blj; }}\n"
        )
        da_terms.append(
            f"    for (int i = 0; i < m; ++i) {{ double s = 0.0;\n"
            f"        for (int l = {lo}; l <= {hi}; ++l)\n"
            f"            s += dm[i + l * ldd] * a[l + {col} * NX];\n"
            f"        c[i + {col} * ldc] = s; }}\n"
        )
        tn_terms.append(
            f"        {{ double s = c[{col} + j * ldc]; const double *ai = a + {col} * NX;\n"
            f"          for (int l = {lo}; l <= {hi}; ++l) s += ai[l] * tj[l];\n"
            f"          c[{col} + j * ldc] = s; }}\n"
        )
    for col, (lo, hi) in enumerate(a_range):
        if hi < lo:
            da_terms.append(f"    for (int i = 0; i < m; ++i) c[i + {col} * ldc] = 0.0;\n")
            tn_terms.append("")
    return (
        "/* C (NX x n) = beta C + A B (B: NX x n, ldb) */\n"
        "static inline void gemm_a_nn(int n, const double *a, const double *b, int ldb,\n"
        "                             double *c, int ldc, int beta)\n{\n"
        "    for (int j = 0; j < n; ++j) {\n        double *cj = c + j * ldc;\n"
        "        if (!beta) for (int i = 0; i < NX; ++i) cj[i] = 0.0;\n"
        + "".join(nn_terms)
        + "    }\n}\n\n"
        "/* C (m x NX) = D (m x NX, ldd) A */\n"
        "static inline void gemm_d_a(int m, const double *dm, int ldd, const double *a,\n"
        "                            double *c, int ldc)\n{\n" + "".join(da_terms) + "}\n\n"
        "/* C (NX x n) += A' T (T: NX x n, ldt) */\n"
        "static inline void gemm_a_tn(int n, const double *a, const double *t, int ldt,\n"
        "                             double *c, int ldc)\n{\n"
        "    for (int j = 0; j < n; ++j) {\n        const double *tj = t + j * ldt;\n"
        + "".join(tn_terms)
        + "    }\n}\n"
    )


def _problem(built: Ocp) -> str:
    """Dimensions and constant tables of the condensing (``${problem}``)."""
    spec, stage, term = built.spec, built.stage_fn, built.term_fn
    defs = {
        "NN": spec.horizon,
        "NX": built.nx,
        "NU": NU,
        "NZ": built.nz,
        "NR": built.nr,
        "NS": built.ns,
        "NC0": built.n_first,
        "K_SPEED": built.k_speed,
        "NCP": built.n_path,
        "NCN": built.n_term,
        "LM_INDEX": built.lm_index,
        "SLACK_PENALTY": repr(float(spec.slack_penalty)),
        "SLACK_HESSIAN": repr(float(spec.slack_hessian)),
        "N_SLACK_ENTRIES": len(built.slack_entries),
        "N_CX_COLS": len(built.cx_cols),
        "SZ_ARG": max(stage.sz_arg(), term.sz_arg()),
        "SZ_RES": max(stage.sz_res(), term.sz_res()),
        "SZ_IW": max(stage.sz_iw(), term.sz_iw()),
        "SZ_W": max(stage.sz_w(), term.sz_w()),
    }
    out = [f"#define {k} {v}\n" for k, v in defs.items()]
    out.append(c_array("ROW_LO", "double", built.row_lo))
    out.append(c_array("ROW_HI", "double", built.row_hi))
    unbounded = spec.u_low is None
    out.append(c_array("U_LO", "double", (-math.inf,) * NU if unbounded else spec.u_low))
    out.append(c_array("U_HI", "double", (math.inf,) * NU if unbounded else spec.u_high))
    ent = built.slack_entries
    out.append(c_array("SLACK_ROW", "int", [e[0] for e in ent]))
    out.append(c_array("SLACK_GROUP", "int", [e[1] for e in ent]))
    out.append(c_array("SLACK_SIGN", "double", [e[2] for e in ent]))
    out.append(c_array("CX_COLS", "int", built.cx_cols))
    return "".join(out)


def _row_tables(built: Ocp) -> str:
    """Stage, local index and slack group (per side) of every row (``${row_tables}``)."""
    n = built.spec.horizon
    stage_of, local_of, row0 = [], [], []
    for k in range(n + 1):
        row0.append(len(stage_of))
        skip = built.n_first if (0 < k < n and k >= built.k_speed) else 0
        nck = built.n_first if k == 0 else (built.n_path - skip if k < n else built.n_term)
        for i in range(nck):
            stage_of.append(k)
            local_of.append(skip + i)
    row0.append(len(stage_of))
    if len(stage_of) != built.nr:
        raise AssertionError("row tables disagree with the formulation")
    grp_lo, grp_hi = [-1] * built.nr, [-1] * built.nr
    for r, grp, sign in built.slack_entries:
        if sign > 0:
            grp_lo[r] = grp
        else:
            grp_hi[r] = grp
    return "".join(
        [
            c_array("ROW_STAGE", "int", stage_of),
            c_array("ROW_LOCAL", "int", local_of),
            c_array("STAGE_ROW0", "int", row0),
            c_array("GRP_LO", "int", grp_lo),
            c_array("GRP_HI", "int", grp_hi),
        ]
    )


def source(built: Ocp) -> str:
    """The C of both QP back ends for one formulation (condensing, then Riccati), and
    the applied command's filters (``c/filters.c``)."""
    condensing = _template("condensing.c").substitute(
        problem=_problem(built), a_products=_a_products(built.a_range)
    )
    riccati = _template("riccati.c").substitute(row_tables=_row_tables(built))
    filters = resources.files(__package__).joinpath("c", "filters.c").read_text("utf-8")
    return condensing + riccati + filters
