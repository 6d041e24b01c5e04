method: bnf
