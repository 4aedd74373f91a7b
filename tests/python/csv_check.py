"""Loads a `batchrl inspect DIR --csv` table with pandas, as a user would
(`pandas.read_csv(path)`, no options), checks its columns and their types,
and prints every row tab-separated, the value as Python's shortest
round-trip repr, for the end-to-end test to compare with the run logs.

    csv_check.py FILE
"""

import sys

import pandas as pd

COLUMNS = ["env", "batch", "agent", "seed", "iteration", "metric", "value"]


def main(path):
    df = pd.read_csv(path)
    assert list(df.columns) == COLUMNS, list(df.columns)
    for column, kind in [("seed", "i"), ("iteration", "i"), ("value", "f")]:
        assert df[column].dtype.kind == kind, (column, df[column].dtype)
    for r in df.itertuples(index=False):
        print("\t".join([r.env, r.batch, r.agent, str(r.seed), str(r.iteration), r.metric, repr(float(r.value))]))


if __name__ == "__main__":
    main(sys.argv[1])
