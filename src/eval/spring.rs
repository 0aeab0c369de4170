//! The spotting baseline: subsequence DTW by SPRING (Sakurai, Faloutsos and Yamamuro,
//! ICDE 2007), one matcher per training take, each with a threshold from the training
//! takes, on channels z-scored with the training takes' statistics (a stream has no
//! takes to normalise each over). Thresholds come from full DTW between the training takes
//! ([`crate::eval::dtw::distance`], with the same local cost).

use crate::core::recording::Recording;

/// One match: the stream's readings `start..=end` (indices), at DTW distance `distance`,
/// reported when reading `reported` arrived.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// First reading.
    pub start: usize,
    /// Last reading.
    pub end: usize,
    /// Its DTW distance to the template.
    pub distance: f64,
    /// The reading whose arrival reported it.
    pub reported: usize,
}

/// SPRING for one template: O(m) time and memory per reading.
#[derive(Clone, Debug)]
pub struct Spring {
    /// (m, C) the template.
    template: Vec<f64>,
    channels: usize,
    epsilon: f64,
    /// D(t, i) and S(t, i) for i = 1..=m at the last reading.
    d: Vec<f64>,
    s: Vec<usize>,
    next_d: Vec<f64>,
    next_s: Vec<usize>,
    best: Option<Match>,
    t: usize,
}

impl Spring {
    /// A matcher for `template` ((m, C) time-major), reporting matches closer than
    /// `epsilon`.
    pub fn new(template: Vec<f64>, channels: usize, epsilon: f64) -> Self {
        let m = template.len() / channels;
        Self {
            template,
            channels,
            epsilon,
            d: vec![f64::INFINITY; m],
            s: vec![0; m],
            next_d: vec![f64::INFINITY; m],
            next_s: vec![0; m],
            best: None,
            t: 0,
        }
    }

    /// The threshold a match must be under.
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    /// Feeds one reading; returns a match it lets SPRING report.
    pub fn push(&mut self, x: &[f64]) -> Option<Match> {
        let (t, c) = (self.t, self.channels);
        let m = self.d.len();
        // D(t, 0) = 0 and S(t, 0) = t: a match may start at any reading ("star padding").
        let (mut left_d, mut left_s) = (0.0, t);
        let (mut diag_d, mut diag_s) = (0.0, t);
        for i in 0..m {
            let y = &self.template[i * c..(i + 1) * c];
            let cost: f64 = x.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum();
            let (up_d, up_s) = (self.d[i], self.s[i]);
            let (mut best, mut from) = (left_d, left_s);
            if diag_d < best {
                (best, from) = (diag_d, diag_s);
            }
            if up_d < best {
                (best, from) = (up_d, up_s);
            }
            (self.next_d[i], self.next_s[i]) = (cost + best, from);
            (left_d, left_s) = (self.next_d[i], self.next_s[i]);
            (diag_d, diag_s) = (up_d, up_s);
        }
        std::mem::swap(&mut self.d, &mut self.next_d);
        std::mem::swap(&mut self.s, &mut self.next_s);
        let mut out = None;
        if let Some(b) = self.best {
            // Reported once no path still under way can beat it or overlaps it.
            if self.d.iter().zip(&self.s).all(|(&d, &s)| d >= b.distance || s > b.end) {
                out = Some(Match { reported: t, ..b });
                self.best = None;
                for (d, &s) in self.d.iter_mut().zip(&self.s) {
                    if s <= b.end {
                        *d = f64::INFINITY;
                    }
                }
            }
        }
        let last = self.d[m - 1];
        if last <= self.epsilon && self.best.is_none_or(|b| last < b.distance) {
            self.best = Some(Match {
                start: self.s[m - 1],
                end: t,
                distance: last,
                reported: t,
            });
        }
        self.t += 1;
        out
    }
}

/// Per-channel mean and inverse standard deviation over `takes`.
pub fn channel_stats(takes: &[&Recording]) -> (Vec<f64>, Vec<f64>) {
    let c = takes.first().map_or(1, |r| r.channels());
    let n = takes.iter().map(|r| r.len()).sum::<usize>().max(1) as f64;
    let mut mean = vec![0.0; c];
    for (_, v) in takes.iter().flat_map(|r| r.readings()) {
        mean.iter_mut().zip(v).for_each(|(m, x)| *m += x / n);
    }
    let mut var = vec![0.0; c];
    for (_, v) in takes.iter().flat_map(|r| r.readings()) {
        var.iter_mut()
            .zip(v)
            .zip(&mean)
            .for_each(|((s, x), m)| *s += (x - m) * (x - m) / n);
    }
    let inv = var
        .iter()
        .map(|v| if *v > 1e-24 { 1.0 / v.sqrt() } else { 0.0 })
        .collect();
    (mean, inv)
}

/// `r`'s values z-scored with `stats`, (T, C) time-major.
pub fn scaled(r: &Recording, (mean, inv): &(Vec<f64>, Vec<f64>)) -> Vec<f64> {
    r.readings()
        .flat_map(|(_, v)| v.iter().zip(mean).zip(inv).map(|((x, m), s)| (x - m) * s))
        .collect()
}

/// A template's threshold from its DTW distances to the other training takes of its own
/// class and of the others: halfway from the farthest of its own to the nearest of the
/// others', or half the nearest of the others' when it is its class's only take.
pub fn threshold(own: &[f64], others: &[f64]) -> f64 {
    let nearest_other = others.iter().copied().fold(f64::INFINITY, f64::min);
    match own.iter().copied().reduce(f64::max) {
        None => 0.5 * nearest_other,
        Some(far) if far < nearest_other => 0.5 * (far + nearest_other),
        Some(_) => nearest_other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::dtw::{distance, DtwSeries};

    /// Every subsequence's DTW distance to the template, by brute force.
    fn best_subsequence(stream: &[f64], template: &[f64]) -> (usize, usize, f64) {
        let series = |v: &[f64]| DtwSeries::scaled(1, v.to_vec());
        let mut best = (0, 0, f64::INFINITY);
        for a in 0..stream.len() {
            for b in a..stream.len() {
                let d = distance(&series(&stream[a..=b]), &series(template));
                if d < best.2 {
                    best = (a, b, d);
                }
            }
        }
        best
    }

    #[test]
    fn the_reported_match_is_the_best_subsequence() {
        let template = [0.0, 1.0, 2.0, 1.0];
        let stream = [5.0, 5.0, 0.1, 1.1, 2.0, 2.1, 0.9, 5.0, 6.0, 5.0, 5.0, 5.0];
        let (a, b, d) = best_subsequence(&stream, &template);
        let mut spring = Spring::new(template.to_vec(), 1, 1.0);
        let found: Vec<Match> = stream.iter().filter_map(|x| spring.push(&[*x])).collect();
        assert_eq!(found.len(), 1, "{found:?}");
        let m = found[0];
        assert_eq!((m.start, m.end), (a, b));
        assert!((m.distance - d).abs() < 1e-12);
        assert!(m.reported > m.end, "reported after its end: {m:?}");
    }

    #[test]
    fn nothing_is_reported_above_the_threshold() {
        let template = [0.0, 1.0, 2.0, 1.0];
        let stream = [5.0, 4.0, 5.0, 6.0, 5.0, 4.0];
        let mut spring = Spring::new(template.to_vec(), 1, 1.0);
        assert!(stream.iter().all(|x| spring.push(&[*x]).is_none()));
    }

    #[test]
    fn thresholds_sit_between_a_class_and_the_others() {
        assert_eq!(threshold(&[2.0, 4.0], &[10.0, 8.0]), 6.0);
        assert_eq!(threshold(&[], &[10.0, 8.0]), 4.0);
        assert_eq!(threshold(&[9.0], &[8.0]), 8.0);
    }
}
