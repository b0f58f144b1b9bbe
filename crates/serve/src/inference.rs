//! The inference worker: one thread owns the policy and answers jobs in arrival order.
//!
//! Network tasks never run the model. Each connection has at most one job in flight (the
//! protocol is request-reply), so first-come first-served is also fair between clients: with
//! N clients waiting, each waits for at most N-1 other inferences. A panic inside one inference
//! fails that request only; the worker goes on, and [`InferenceQueue::is_alive`] (what
//! `/healthz` reports) turns false only if the thread itself ends.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use sp_policy::{DiffusionPolicy, ObsHistory};
use tokio::sync::oneshot;

use crate::ServeError;

/// Executable actions (Ta, Da) and the time inference took.
#[derive(Debug, Clone)]
pub struct Inference {
    pub actions: Vec<Vec<f32>>,
    pub infer_ms: f64,
}

/// What a job gives back: its result, the RNG advanced, and the history with its frames'
/// encoder features.
#[derive(Debug)]
pub struct Answer {
    pub result: Result<Inference, String>,
    pub rng: ChaCha8Rng,
    pub history: ObsHistory,
}

struct Job {
    history: ObsHistory,
    rng: ChaCha8Rng,
    reply: oneshot::Sender<Answer>,
}

/// A handle to the worker thread; cloned by every connection.
#[derive(Clone)]
pub struct InferenceQueue {
    jobs: mpsc::Sender<Job>,
    alive: Arc<AtomicBool>,
}

/// What the worker runs for each job: executable actions for a history (which keeps the
/// encoder features of its frames for the connection's next request), or why not.
type Act = Box<dyn FnMut(&mut ObsHistory, &mut ChaCha8Rng) -> Result<Vec<Vec<f32>>, String> + Send>;

/// Marks the worker gone when its thread ends, however it ends.
struct AliveGuard(Arc<AtomicBool>);

impl Drop for AliveGuard {
    fn drop(&mut self) {
        self.0.store(false, Ordering::SeqCst);
    }
}

/// The text of a panic's payload.
fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

impl InferenceQueue {
    /// Starts the worker thread that owns `policy`.
    pub fn start(policy: DiffusionPolicy) -> Result<(Self, JoinHandle<()>), ServeError> {
        Self::start_with(Box::new(move |history, rng| {
            policy.act(history, rng).map_err(|e| e.to_string())
        }))
    }

    fn start_with(mut act: Act) -> Result<(Self, JoinHandle<()>), ServeError> {
        let (jobs, inbox) = mpsc::channel::<Job>();
        let alive = Arc::new(AtomicBool::new(true));
        let guard = AliveGuard(alive.clone());
        let handle = std::thread::Builder::new()
            .name("inference".into())
            .spawn(move || {
                let _guard = guard;
                for mut job in inbox {
                    let started = Instant::now();
                    let outcome = catch_unwind(AssertUnwindSafe(|| act(&mut job.history, &mut job.rng)));
                    let result = match outcome {
                        Ok(actions) => actions.map(|actions| Inference {
                            actions,
                            infer_ms: started.elapsed().as_secs_f64() * 1e3,
                        }),
                        Err(payload) => Err(format!("the policy panicked: {}", panic_text(payload.as_ref()))),
                    };
                    let _ = job.reply.send(Answer {
                        result,
                        rng: job.rng,
                        history: job.history,
                    });
                }
            })
            .map_err(|source| ServeError::Io {
                what: "starting the inference thread".into(),
                source,
            })?;
        Ok((Self { jobs, alive }, handle))
    }

    /// Whether the worker thread still takes jobs.
    pub fn is_alive(&self) -> bool {
        self.alive.load(Ordering::SeqCst)
    }

    /// Queues one inference and waits for it; the RNG comes back advanced and the history with
    /// its frames' features.
    pub async fn infer(&self, history: ObsHistory, rng: ChaCha8Rng) -> Result<Answer, ServeError> {
        let (reply, answer) = oneshot::channel();
        self.jobs
            .send(Job { history, rng, reply })
            .map_err(|_| ServeError::WorkerGone)?;
        answer.await.map_err(|_| ServeError::WorkerGone)
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn a_panicking_inference_fails_its_request_and_the_worker_goes_on() {
        let mut calls = 0;
        let act: Act = Box::new(move |_, _| {
            calls += 1;
            if calls == 1 {
                panic!("bad tensor shape");
            }
            Ok(vec![vec![1.0, 2.0]])
        });
        let (queue, _worker) = InferenceQueue::start_with(act).unwrap();
        let runtime = tokio::runtime::Builder::new_current_thread().build().unwrap();
        let ask = || runtime.block_on(queue.infer(ObsHistory::new(2), ChaCha8Rng::seed_from_u64(0)));
        let first = ask().unwrap().result;
        assert!(first.unwrap_err().contains("panicked: bad tensor shape"));
        assert!(queue.is_alive());
        let second = ask().unwrap().result;
        assert_eq!(second.unwrap().actions, vec![vec![1.0, 2.0]]);
    }

    #[test]
    fn the_queue_reports_a_worker_that_is_gone() {
        let (queue, worker) = InferenceQueue::start_with(Box::new(|_, _| Ok(Vec::new()))).unwrap();
        assert!(queue.is_alive());
        // Dropping every sender ends the worker's loop, as a dead thread would.
        let alive = queue.alive.clone();
        drop(queue);
        worker.join().unwrap();
        assert!(!alive.load(Ordering::SeqCst));
    }
}
