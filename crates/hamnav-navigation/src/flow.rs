//! How a stage of the loop goes on or ends the run: [`Flow`] is [`ControlFlow`] with the
//! run's [`End`] (a status and a sentence), so every stage stops the run the same way.

use std::ops::ControlFlow;

use crate::record::NavigationStatus;

/// How a run ends when a stage stops it.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct End {
    /// The run's status.
    pub(crate) status: NavigationStatus,
    /// A sentence about it.
    pub(crate) message: String,
}

/// A stage's result: go on with `T`, or end the run.
pub(crate) type Flow<T> = ControlFlow<End, T>;
