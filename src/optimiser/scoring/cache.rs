//! Every record evaluated so far ([`Cache`]): a GA meets the same genotypes again, and
//! each is scored once; the order of first evaluation is the run's evaluation count.

use crate::error::Result;
use crate::features::FeatureSet;
use crate::optimiser::objectives::{MctSource, Record};
use crate::optimiser::problem::Scorer;
use std::collections::BTreeMap;

/// Every record evaluated so far, with the order of first evaluation (the count of
/// distinct evaluations is `order.len()`).
#[derive(Clone, Debug, Default)]
pub struct Cache {
    pub map: BTreeMap<FeatureSet, Record>,
    pub order: Vec<FeatureSet>,
}

impl Cache {
    pub fn insert(&mut self, r: Record) {
        if !self.map.contains_key(&r.set) {
            self.order.push(r.set);
        }
        self.map.insert(r.set, r);
    }

    /// Records of `sets`, scoring (in one batch) those not cached yet.
    pub fn evaluate(
        &mut self,
        scorer: &mut dyn Scorer,
        sets: &[FeatureSet],
        progress: &mut dyn FnMut(u64),
    ) -> Result<Vec<Record>> {
        let mut todo: Vec<FeatureSet> = Vec::new();
        for s in sets {
            if !self.map.contains_key(s) && !todo.contains(s) {
                todo.push(*s);
            }
        }
        if !todo.is_empty() {
            for r in scorer.score(&todo, progress)? {
                self.insert(r);
            }
            // a cost model's fit moved: its earlier predictions follow
            for r in self.map.values_mut() {
                if r.mct_src == MctSource::Model {
                    scorer.refresh(r);
                }
            }
        }
        Ok(sets.iter().map(|s| self.map[s].clone()).collect())
    }

    pub fn records(&self) -> Vec<Record> {
        self.order.iter().map(|s| self.map[s].clone()).collect()
    }
}
