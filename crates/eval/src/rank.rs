//! Average rank (spec/pipeline.md 6.7).

/// Ranks of `values`, ascending (1 = lowest); exactly equal values share the mean of the
/// places they occupy (two values tied for places 2 and 3 both get 2.5). NaN ranks last.
pub fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut out = vec![0.0; values.len()];
    let mut start = 0;
    while start < order.len() {
        let value = values[order[start]];
        let end = order[start..]
            .iter()
            .position(|&i| values[i] != value && !(values[i].is_nan() && value.is_nan()))
            .map_or(order.len(), |k| start + k);
        // Places start+1 ..= end share their mean.
        let shared = (start + 1 + end) as f64 / 2.0;
        for &i in &order[start..end] {
            out[i] = shared;
        }
        start = end;
    }
    out
}

/// Each method's mean rank over `columns` (each column holds one value per method, in
/// method order). `None` for every method when there is no column.
pub fn average_ranks(columns: &[Vec<f64>], methods: usize) -> Vec<Option<f64>> {
    if columns.is_empty() {
        return vec![None; methods];
    }
    let mut sums = vec![0.0; methods];
    for column in columns {
        for (sum, rank) in sums.iter_mut().zip(ranks(column)) {
            *sum += rank;
        }
    }
    sums.into_iter()
        .map(|s| Some(s / columns.len() as f64))
        .collect()
}
