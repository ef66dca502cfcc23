//! Fair share of the fleet: which running jobs a lease takes its candidates
//! from, when several could serve it (both engines).
//!
//! Leases used to go to the oldest job first, so a small job submitted
//! after a big one sat still while the big one ran (`apex up --demo`'s ZDT1
//! job stayed at generation 9 of 60 while the corner ran). Now:
//!
//! * **between teams by weight**: the candidates a lease takes are spread so
//!   that each team's candidates *in flight* (leased, not yet reported),
//!   divided by the team's weight, come out as even as possible;
//! * **between a team's jobs round-robin**: within a team's share, the same
//!   evening-out over its running jobs, each job counting its own current
//!   generation's candidates in flight.
//!
//! Counting what is in flight, rather than what a team or job was served in
//! the past, keeps no state beyond the candidates' own status and gives no
//! credit for idle time: a team that comes back after a quiet night starts
//! level with the others, not ahead. What the evening-out cannot decide (a
//! lease smaller than the number of jobs with work, all with nothing in
//! flight — one worker leasing one candidate at a time) goes to the job
//! least recently served (the oldest `updated_at`: a report or an advance
//! touches it), so such leases go round the jobs in turn. Water-filling is
//! work-conserving: a job with nothing left to lease gives its share to the
//! others.
//!
//! None of this touches a front: results are told in candidate-id order
//! whatever order they were leased in.

use std::collections::BTreeMap;

use crate::types::TeamId;

/// A running job that could serve the asks of one lease pick.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Contender {
    pub team: TeamId,
    /// The team's fair-share weight (at least 1).
    pub weight: u64,
    /// Its current generation's candidates leased now, picks of this call
    /// included.
    pub in_flight: u64,
    /// `false` once it has shown it has no more pending candidates.
    pub open: bool,
}

/// How many of `need` candidates each contender gives (same order). The
/// contenders come least recently served first, which breaks ties.
pub(crate) fn allocate(contenders: &[Contender], need: u64) -> Vec<u64> {
    let mut out = vec![0; contenders.len()];
    if need == 0 {
        return out;
    }
    // Teams in order of first appearance, i.e. by their least recently
    // served job.
    let mut teams: Vec<TeamId> = Vec::new();
    let mut members: BTreeMap<TeamId, Vec<usize>> = BTreeMap::new();
    for (i, c) in contenders.iter().enumerate() {
        if !members.contains_key(&c.team) {
            teams.push(c.team);
        }
        members.entry(c.team).or_default().push(i);
    }
    let level: Vec<Item> = teams
        .iter()
        .map(|t| {
            let jobs = &members[t];
            let open = jobs.iter().any(|&i| contenders[i].open);
            Item {
                base: jobs.iter().map(|&i| contenders[i].in_flight).sum(),
                weight: jobs
                    .iter()
                    .map(|&i| contenders[i].weight)
                    .max()
                    .unwrap_or(1),
                cap: if open { need } else { 0 },
            }
        })
        .collect();
    let per_team = water_fill(&level, need);
    for (t, amount) in teams.iter().zip(per_team) {
        let jobs = &members[t];
        let items: Vec<Item> = jobs
            .iter()
            .map(|&i| Item {
                base: contenders[i].in_flight,
                weight: 1,
                cap: if contenders[i].open { amount } else { 0 },
            })
            .collect();
        for (&i, a) in jobs.iter().zip(water_fill(&items, amount)) {
            out[i] = a;
        }
    }
    out
}

/// One bucket of a water-filling: what it holds, how wide it is, how much
/// more it can take.
#[derive(Clone, Copy, Debug)]
struct Item {
    base: u64,
    weight: u64,
    cap: u64,
}

/// Pours `amount` units over the items so that the highest `(base + a) /
/// weight` is as low as it can be, each `a` at most its `cap`; what is
/// left level goes to the items first in order. Answers each item's `a`;
/// their sum is `amount`, or every cap when they hold less.
fn water_fill(items: &[Item], amount: u64) -> Vec<u64> {
    let total_cap = items.iter().map(|i| i.cap).fold(0u64, u64::saturating_add);
    let amount = amount.min(total_cap);
    let take = |level: f64| -> Vec<u64> {
        items
            .iter()
            .map(|i| {
                let full = (level * i.weight.max(1) as f64).floor();
                let room = if full <= i.base as f64 {
                    0
                } else {
                    (full - i.base as f64).min(u64::MAX as f64) as u64
                };
                room.min(i.cap)
            })
            .collect()
    };
    // The highest level that does not overflow `amount`.
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while take(hi).iter().fold(0u64, |a, b| a.saturating_add(*b)) < amount && hi < 1e30 {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = (lo + hi) / 2.0;
        if take(mid).iter().fold(0u64, |a, b| a.saturating_add(*b)) <= amount {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let mut out = take(lo);
    let mut left = amount.saturating_sub(out.iter().sum());
    // The rest, one unit at a time, to the lowest item after its next unit
    // (ties: first in order).
    while left > 0 {
        let next = (0..items.len())
            .filter(|&k| out[k] < items[k].cap)
            .min_by(|&a, &b| {
                let ra = (items[a].base + out[a] + 1) as f64 / items[a].weight.max(1) as f64;
                let rb = (items[b].base + out[b] + 1) as f64 / items[b].weight.max(1) as f64;
                ra.total_cmp(&rb).then(a.cmp(&b))
            });
        let Some(k) = next else { break };
        out[k] += 1;
        left -= 1;
    }
    out
}

/// Picks up to `need` pending candidates fairly among contenders, in
/// rounds: each round [`Picker::round`] says how many to take from which
/// job, the engine fetches up to that many (in candidate order, none given
/// before) and reports what it got with [`Picker::got`]; a job that had
/// fewer than its share is closed, and the next round pours the rest over
/// the others.
pub(crate) struct Picker {
    contenders: Vec<Contender>,
    left: u64,
}

impl Picker {
    pub(crate) fn new(contenders: Vec<Contender>, need: u64) -> Picker {
        Picker {
            contenders,
            left: need,
        }
    }

    /// The next round: (contender, how many) pairs; `None` when done.
    pub(crate) fn round(&self) -> Option<Vec<(usize, u64)>> {
        if self.left == 0 {
            return None;
        }
        let round: Vec<(usize, u64)> = allocate(&self.contenders, self.left)
            .into_iter()
            .enumerate()
            .filter(|&(_, n)| n > 0)
            .collect();
        (!round.is_empty()).then_some(round)
    }

    /// Contender `k`, asked for `asked`, gave `got`.
    pub(crate) fn got(&mut self, k: usize, asked: u64, got: u64) {
        if got < asked {
            self.contenders[k].open = false;
        }
        self.contenders[k].in_flight += got;
        self.left = self.left.saturating_sub(got);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use uuid::Uuid;

    fn team(n: u128) -> TeamId {
        TeamId(Uuid::from_u128(n))
    }

    fn job(t: u128, weight: u64, in_flight: u64) -> Contender {
        Contender {
            team: team(t),
            weight,
            in_flight,
            open: true,
        }
    }

    #[test]
    fn teams_share_by_weight_and_jobs_of_a_team_evenly() {
        // Team 1 (weight 1): one job; team 2 (weight 3): two jobs.
        let c = [job(1, 1, 0), job(2, 3, 0), job(2, 3, 0)];
        assert_eq!(allocate(&c, 40), vec![10, 15, 15]);
        // What is in flight counts: team 2 already holds 30.
        let c = [job(1, 1, 0), job(2, 3, 20), job(2, 3, 10)];
        assert_eq!(allocate(&c, 10), vec![10, 0, 0]);
        let c = [job(1, 1, 0), job(2, 3, 20), job(2, 3, 10)];
        assert_eq!(allocate(&c, 30), vec![15, 3, 12]);
    }

    #[test]
    fn a_small_lease_goes_to_the_least_recently_served_and_nothing_is_lost() {
        let c = [job(1, 1, 0), job(1, 1, 0), job(2, 1, 0)];
        assert_eq!(allocate(&c, 1), vec![1, 0, 0]);
        assert_eq!(allocate(&c, 2), vec![1, 0, 1]);
        assert_eq!(allocate(&c, 3), vec![1, 1, 1]);
        assert_eq!(allocate(&c, 0), vec![0, 0, 0]);
        // A closed job's share goes to the rest.
        let mut c = vec![job(1, 1, 0), job(2, 1, 0)];
        c[0].open = false;
        assert_eq!(allocate(&c, 7), vec![0, 7]);
        c[1].open = false;
        assert_eq!(allocate(&c, 7), vec![0, 0]);
    }

    #[test]
    fn shares_always_add_up() {
        for need in [1u64, 2, 3, 5, 17, 100, 1000, 123_457] {
            for weights in [[1u64, 1, 1], [1, 2, 7], [1000, 1, 3]] {
                let c: Vec<Contender> = weights
                    .iter()
                    .enumerate()
                    .map(|(i, &w)| job(i as u128, w, (i as u64) * 3))
                    .collect();
                let a = allocate(&c, need);
                assert_eq!(a.iter().sum::<u64>(), need, "{need} {weights:?}: {a:?}");
            }
        }
    }

    #[test]
    fn the_picker_pours_an_exhausted_jobs_share_over_the_others() {
        let mut pending = [2u64, 100, 100];
        let mut taken = [0u64; 3];
        let mut picker = Picker::new(vec![job(1, 1, 0), job(2, 1, 0), job(3, 1, 0)], 30);
        let mut rounds = 0;
        while let Some(round) = picker.round() {
            rounds += 1;
            for (k, n) in round {
                let got = n.min(pending[k]);
                pending[k] -= got;
                taken[k] += got;
                picker.got(k, n, got);
            }
        }
        assert_eq!(taken, [2, 14, 14]);
        assert_eq!(rounds, 2);
    }
}
