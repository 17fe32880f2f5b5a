"""Learning core of the global self-stabilizer (Eq. 9–30; docs/design.md#learned-stabilizer).

features (mRMR selection, Table 7 report) · bases (Gaussian bases, Eq. 10–11) · values
(soft-aggregation TD, Eq. 18, 20–21) · rbf_mapping (B(x), Eq. 22–30) · selection (Eq. 16–17) ·
model_file (versioned npz + JSON header, no pickle).
"""
