//! Learning from recognitions on a thread of its own, at the lowest CPU priority: a
//! Baum-Welch run over a gesture's examples takes milliseconds, and a gesture that ends
//! meanwhile must not wait for it (paper section 3: classification is the real-time part).
//!
//! The trainer works on a copy of one gesture ([`Bank::detached`]) and hands back the
//! prepared change; the recognizer journals and applies it only if its bank has not changed
//! since the copy was taken, and otherwise trains the example again. It encodes the change's
//! journal record too, so the recognizer only writes it. One job at a time, so
//! examples are learned in the order they were recognised.

use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Instant;

use super::store::Change;
use crate::core::bank::{Bank, BankError, Example, Op, Update};

/// An example to train into a copy of its gesture.
pub struct Job<T> {
    /// The gesture.
    pub gesture: String,
    /// A bank holding only that gesture, from [`Bank::detached`].
    pub bank: Bank,
    /// The example.
    pub example: Example,
    /// What the caller wants back with the result.
    pub tag: T,
}

/// A finished job.
pub struct Done<T> {
    /// The gesture.
    pub gesture: String,
    /// The example, to train again if the result comes too late to apply.
    pub example: Example,
    /// The change to apply, or why there is none.
    pub update: Result<Update, BankError>,
    /// Its journal record (`Op::Learn`), encoded here rather than on the recognizer's thread.
    pub record: Option<Change>,
    /// How long training took.
    pub train_ms: f64,
    /// The job's tag.
    pub tag: T,
}

/// The training thread and the job it is working on.
pub struct Trainer<T> {
    jobs: Option<mpsc::Sender<Job<T>>>,
    done: mpsc::Receiver<Done<T>>,
    busy: bool,
    /// Most of one core it may use, and when it may start the next job to stay within it.
    share: f64,
    rested_at: Instant,
    thread: Option<JoinHandle<()>>,
}

impl<T: Send + 'static> Trainer<T> {
    /// Starts the thread, to use at most `share` of one core; `wake` is called after each
    /// job, so that a caller waiting for something else looks at the result.
    pub fn spawn(share: f64, wake: impl Fn() + Send + 'static) -> std::io::Result<Self> {
        let (jobs, inbox) = mpsc::channel::<Job<T>>();
        let (outbox, done) = mpsc::channel();
        let thread = std::thread::Builder::new().name("trainer".into()).spawn(move || {
            super::priority::lower_this_thread();
            for job in inbox {
                let t0 = Instant::now();
                let update = job.bank.prepare_learn(&job.gesture, job.example.clone());
                let record = update.as_ref().ok().map(|u| {
                    Change::new(&Op::Learn {
                        gesture: job.gesture.clone(),
                        trained: Box::new(u.trained.clone()),
                    })
                });
                let done = Done {
                    record,
                    gesture: job.gesture,
                    example: job.example,
                    update,
                    train_ms: t0.elapsed().as_secs_f64() * 1e3,
                    tag: job.tag,
                };
                if outbox.send(done).is_err() {
                    break;
                }
                wake();
            }
        })?;
        Ok(Self {
            jobs: Some(jobs),
            done,
            busy: false,
            share: share.clamp(0.01, 1.0),
            rested_at: Instant::now(),
            thread: Some(thread),
        })
    }

    /// Whether it can take a job: none running, and it has rested long enough after the
    /// last one to keep within its share of the core.
    pub fn idle(&self) -> bool {
        !self.busy && Instant::now() >= self.rested_at
    }

    /// Whether a job is running.
    pub fn busy(&self) -> bool {
        self.busy
    }

    /// Starts a job; gives it back if the thread is gone.
    pub fn submit(&mut self, job: Job<T>) -> Result<(), Box<Job<T>>> {
        debug_assert!(!self.busy, "one job at a time");
        let jobs = self.jobs.as_ref().expect("set until drop");
        jobs.send(job).map_err(|e| Box::new(e.0))?;
        self.busy = true;
        Ok(())
    }

    /// The finished job, if it has finished.
    pub fn try_done(&mut self) -> Option<Done<T>> {
        if !self.busy {
            return None;
        }
        match self.done.try_recv() {
            Ok(d) => Some(self.finished(d)),
            Err(mpsc::TryRecvError::Empty) => None,
            Err(mpsc::TryRecvError::Disconnected) => self.lost(),
        }
    }

    /// Waits for the job being worked on, if any.
    pub fn wait(&mut self) -> Option<Done<T>> {
        if !self.busy {
            return None;
        }
        match self.done.recv() {
            Ok(d) => Some(self.finished(d)),
            Err(_) => self.lost(),
        }
    }

    fn finished(&mut self, d: Done<T>) -> Done<T> {
        self.busy = false;
        let rest = d.train_ms * (1.0 / self.share - 1.0);
        self.rested_at = Instant::now() + std::time::Duration::from_secs_f64(rest / 1e3);
        d
    }

    fn lost(&mut self) -> Option<Done<T>> {
        tracing::error!("the training thread stopped; an example from a recognition was not learned");
        self.busy = false;
        None
    }
}

impl<T> Drop for Trainer<T> {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::bank::{DecisionConfig, Origin};
    use crate::core::config::Preset;
    use crate::core::hmm::Observations;

    fn example(symbols: Vec<u16>) -> Example {
        Example::new(Observations::single(symbols), None, Origin::Auto, 0)
    }

    #[test]
    fn a_job_gives_what_training_the_whole_bank_gives() {
        let mut bank = Bank::new(Preset::PaperB.config().model, DecisionConfig::default(), &[16], &[]).unwrap();
        bank.learn("a", example(vec![0, 1, 2, 3, 4, 5])).unwrap();
        bank.learn("b", example(vec![9, 9, 8, 8, 7, 7])).unwrap();
        bank.learn("a", example(vec![0, 1, 1, 2, 3, 5])).unwrap();
        let new = example(vec![0, 0, 1, 2, 4, 5]);
        let expected = bank.prepare_learn("a", new.clone()).unwrap();

        let (woke_tx, woke) = mpsc::channel();
        let mut trainer = Trainer::spawn(1.0, move || woke_tx.send(()).unwrap()).unwrap();
        assert!(trainer.idle());
        let job = Job {
            gesture: "a".into(),
            bank: bank.detached("a"),
            example: new,
            tag: 7u32,
        };
        assert!(trainer.submit(job).is_ok());
        assert!(!trainer.idle());
        let done = trainer.wait().expect("a result");
        woke.recv().expect("woken after the job");
        assert_eq!(done.tag, 7);
        assert_eq!(done.update.unwrap(), expected);
        assert!(trainer.idle() && trainer.try_done().is_none());
    }
}
