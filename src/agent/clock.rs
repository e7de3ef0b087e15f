//! The episode bookkeeping every agent shares: whether an episode is open, the
//! episode / step counters that [`AgentError::NonFinite`] names, the steps taken in
//! all, and the checks at the start of `begin_episode` / `step`. One field per agent.

use super::AgentError;

/// Where an agent is in its run: the open episode (if any), its step, the total.
///
/// `episode` counts the episodes ended or abandoned (a `begin_episode` inside an open
/// episode abandons it); `step` is the step within the current episode (0 at its
/// first observation).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct EpisodeClock {
    in_episode: bool,
    episode: usize,
    step: usize,
    total_steps: u64,
}

impl EpisodeClock {
    /// Counts an abandoned episode and restarts the step count; the new episode is
    /// not open until [`open`](Self::open). For an agent that opens it only once the
    /// first action is chosen, or that checks the first observation its own way.
    pub fn restart(&mut self) {
        if self.in_episode {
            // the previous episode was abandoned (e.g. after an error): count it
            self.episode += 1;
            self.in_episode = false;
        }
        self.step = 0;
    }

    /// Marks the episode open: `step` may be called.
    pub fn open(&mut self) {
        self.in_episode = true;
    }

    /// [`restart`](Self::restart), the first observation [`check`](Self::check)ed
    /// against `dim`, then [`open`](Self::open): the start of most `begin_episode`s.
    pub fn begin(&mut self, observation: &[f64], dim: usize) -> Result<(), AgentError> {
        self.restart();
        self.check(observation, dim)?;
        self.open();
        Ok(())
    }

    /// The next step of the open episode, counted in the episode;
    /// [`AgentError::NotInEpisode`] (nothing counted) when none is open.
    pub fn next_step(&mut self) -> Result<(), AgentError> {
        if !self.in_episode {
            return Err(AgentError::NotInEpisode);
        }
        self.step += 1;
        Ok(())
    }

    /// [`next_step`](Self::next_step), the observation [`check`](Self::check)ed
    /// against `dim`, then the reward checked finite, in that order: the start of
    /// `step` for the agents that check everything before learning.
    pub fn step(&mut self, reward: f64, observation: &[f64], dim: usize) -> Result<(), AgentError> {
        self.next_step()?;
        self.check(observation, dim)?;
        if !reward.is_finite() {
            return Err(self.non_finite("reward"));
        }
        Ok(())
    }

    /// Counts one step taken (the total over all episodes).
    pub fn count_step(&mut self) {
        self.total_steps += 1;
    }

    /// Ends the open episode (terminated or truncated) and counts it.
    pub fn end(&mut self) {
        self.in_episode = false;
        self.episode += 1;
    }

    /// The observation's dimension ([`check_dim`]), then every entry finite; a bad
    /// entry is [`AgentError::NonFinite`] at the current episode and step.
    pub fn check(&self, observation: &[f64], dim: usize) -> Result<(), AgentError> {
        check_dim(observation, dim)?;
        if observation.iter().any(|x| !x.is_finite()) {
            return Err(self.non_finite("observation"));
        }
        Ok(())
    }

    /// [`AgentError::NonFinite`] for `quantity` at the current episode and step.
    pub fn non_finite(&self, quantity: &str) -> AgentError {
        AgentError::non_finite(quantity, self.episode, self.step)
    }

    /// Episodes ended or abandoned so far.
    pub fn episode(&self) -> usize {
        self.episode
    }

    /// The step within the current episode.
    pub fn step_in_episode(&self) -> usize {
        self.step
    }

    /// Steps taken in all.
    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }
}

/// [`AgentError::ObservationDim`] unless `observation` has `dim` entries.
pub(crate) fn check_dim(observation: &[f64], dim: usize) -> Result<(), AgentError> {
    if observation.len() != dim {
        return Err(AgentError::ObservationDim {
            found: observation.len(),
            expected: dim,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_steps_episodes_and_abandoned_episodes() {
        let mut c = EpisodeClock::default();
        assert_eq!(c.next_step(), Err(AgentError::NotInEpisode));
        assert_eq!(c.step_in_episode(), 0);
        c.begin(&[0.0], 1).unwrap();
        c.step(0.0, &[0.0], 1).unwrap();
        c.count_step();
        c.step(0.0, &[0.0], 1).unwrap();
        c.count_step();
        assert_eq!(
            (c.episode(), c.step_in_episode(), c.total_steps()),
            (0, 2, 2)
        );
        c.end();
        assert_eq!(c.step(0.0, &[0.0], 1), Err(AgentError::NotInEpisode));
        // an open episode abandoned by the next begin is counted
        c.begin(&[0.0], 1).unwrap();
        c.begin(&[0.0], 1).unwrap();
        assert_eq!(
            (c.episode(), c.step_in_episode(), c.total_steps()),
            (2, 0, 2)
        );
    }

    #[test]
    fn checks_in_order_and_names_episode_and_step() {
        let mut c = EpisodeClock::default();
        assert_eq!(
            c.begin(&[f64::NAN, 0.0], 1),
            Err(AgentError::ObservationDim {
                found: 2,
                expected: 1
            })
        );
        assert_eq!(
            c.begin(&[f64::NAN], 1),
            Err(AgentError::non_finite("observation", 0, 0))
        );
        c.begin(&[0.0], 1).unwrap();
        // the observation before the reward; the step is counted before either
        assert_eq!(
            c.step(f64::NAN, &[f64::INFINITY], 1),
            Err(AgentError::non_finite("observation", 0, 1))
        );
        assert_eq!(
            c.step(f64::NAN, &[0.0], 1),
            Err(AgentError::non_finite("reward", 0, 2))
        );
        assert_eq!(c.total_steps(), 0);
    }
}
