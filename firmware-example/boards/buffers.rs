// The buffers of the partition build per board, `(board, (FOLD_V, FOLD_R, SCRATCH_W))`: those of
// the largest model each accepts. Read by build.rs (`include!`) and by `sf-train image`, which
// refuses a model that would not fit, so there is one table.
//
// All three are sized for the reacher's shape (6 inputs, a 64-64 shared trunk, 4 policies × 9
// actions; head width up to 64): 4·9 folded rows of 64 int16 weights, a scratch of 64. The M4F
// and M3 take it with int8 or int16 heads, the M0 with int8 heads only (its sf-infer build
// refuses int16 heads). The universal reacher blob (USFA, models/reacher-usfa.sfb) needs
// 9 folded rows of 64 plus 5·64 int32 first-layer offsets (1216 int16 values, 9 rows) and a
// scratch of 64: it fits the same buffers on every board. A larger model is refused at boot
// with the buffer it exceeds.
#[allow(dead_code)]
const PARTITION_BUFFERS: &[(&str, (usize, usize, usize))] = &[
    ("mps2-an386", (36 * 64, 36, 64)),
    ("lm3s6965evb", (36 * 64, 36, 64)),
    ("microbit", (36 * 64, 36, 64)),
];
