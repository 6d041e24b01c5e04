"""The variants of each table: a name as the paper prints it, a slug for file names, and the
ddmp config fields (or baseline) that make it. Runs are keyed by (mesh, slug), so a variant that
two tables share (Table 3's "DDMP" is Table 4's "LS-no-CW (30 itr.)") runs once."""

DDMP = {"slug": "ddmp", "method": "ddmp", "config": {}}

TABLE1 = {
    "DDMP": DDMP,
    "BNF": {"slug": "bnf", "method": "bnf", "config": {}},
    "GNF": {"slug": "gnf", "method": "gnf", "config": {}},
}

TABLE3 = {
    "PosNet": {"slug": "posnet", "method": "ddmp", "config": {"networks": "posnet"}},
    "PosNet w/o E_Lap": {"slug": "posnet-nolap", "method": "ddmp", "config": {"networks": "posnet", "k_lap": 0.0}},
    "NormNet": {"slug": "normnet", "method": "ddmp", "config": {"networks": "normnet", "output": "vertex_update"}},
    "NormNet w/o E_bnf": {"slug": "normnet-nobnf", "method": "ddmp",
                          "config": {"networks": "normnet", "output": "vertex_update", "k_bnf": 0.0}},
    "DDMP w/o E_con": {"slug": "ddmp-nocon", "method": "ddmp", "config": {"k_con": 0.0, "output": "vertex_update"}},
    "DDMP": DDMP,
}

TABLE4 = {
    "No smooth": {"slug": "smooth-none", "method": "ddmp", "config": {"smoothing": "none"}},
    "BNF": {"slug": "smooth-bnf", "method": "ddmp", "config": {"smoothing": "bnf"}},
    "LS-CW (3 itr.)": {"slug": "smooth-cotan3", "method": "ddmp",
                       "config": {"smoothing": "cotangent", "smoothing_iterations": 3}},
    "LS-no-CW (30 itr.)": DDMP,
}

TABLES = {1: TABLE1, 3: TABLE3, 4: TABLE4}
# Columns of Table 1 that have no implementation here: their paper values are shown, not run.
NOT_IMPLEMENTED = {1: ("DNF", "GCN-D")}
