//! A future polled again at once when it wakes itself while being polled: the plant and the
//! flight node on one thread hand each step to each other through the bus, and each hand-over
//! went back through the runtime (a park: an `epoll_wait` call and its timer bookkeeping, a
//! tenth of a B-dot step).
//!
//! Bounded: after [`ROUNDS`] polls in a row it yields to the runtime, so timers, signals and
//! other tasks (the monitor) still run, and a wake from tokio's cooperative budget (which
//! wakes and returns pending) is honoured there.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Wake, Waker};

/// Polls in a row before the runtime gets the thread back.
const ROUNDS: usize = 64;

/// What the inner future's waker does: inside our poll it only notes the wake (we poll
/// again); outside (a timer, another thread) it wakes the task as usual.
struct Note {
    polling: AtomicBool,
    woke: AtomicBool,
    task: Mutex<Option<Waker>>,
}

impl Wake for Note {
    fn wake(self: Arc<Self>) {
        self.wake_by_ref();
    }

    fn wake_by_ref(self: &Arc<Self>) {
        self.woke.store(true, Ordering::SeqCst);
        if !self.polling.load(Ordering::SeqCst) {
            if let Some(w) = self.task.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
                w.wake_by_ref();
            }
        }
    }
}

/// `fut`, polled again at once while it wakes itself (see the module's text).
pub(super) struct Eager<F> {
    fut: Pin<Box<F>>,
    note: Arc<Note>,
    waker: Waker,
}

impl<F: Future> Eager<F> {
    /// Wraps `fut`.
    pub(super) fn new(fut: F) -> Self {
        let note = Arc::new(Note {
            polling: AtomicBool::new(false),
            woke: AtomicBool::new(false),
            task: Mutex::new(None),
        });
        Self {
            fut: Box::pin(fut),
            waker: Waker::from(note.clone()),
            note,
        }
    }
}

impl<F: Future> Future for Eager<F> {
    type Output = F::Output;

    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<F::Output> {
        let this = self.get_mut();
        {
            let mut task = this.note.task.lock().unwrap_or_else(|e| e.into_inner());
            if !task.as_ref().is_some_and(|w| w.will_wake(cx.waker())) {
                *task = Some(cx.waker().clone());
            }
        }
        let mut inner = Context::from_waker(&this.waker);
        for _ in 0..ROUNDS {
            this.note.woke.store(false, Ordering::SeqCst);
            this.note.polling.store(true, Ordering::SeqCst);
            let r = this.fut.as_mut().poll(&mut inner);
            this.note.polling.store(false, Ordering::SeqCst);
            if r.is_ready() {
                return r;
            }
            // A wake that came while we polled (the other node sent a frame): poll again.
            // One after `polling` was cleared went to the task's waker itself.
            if !this.note.woke.load(Ordering::SeqCst) {
                return Poll::Pending;
            }
        }
        // Rounds used up while it keeps waking: the runtime polls us again after its turn.
        cx.waker().wake_by_ref();
        Poll::Pending
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pending `n` times, waking itself each time: the wrapper needs no runtime turn for it.
    struct SelfWaking(usize);

    impl Future for SelfWaking {
        type Output = ();
        fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<()> {
            if self.0 == 0 {
                return Poll::Ready(());
            }
            self.0 -= 1;
            cx.waker().wake_by_ref();
            Poll::Pending
        }
    }

    #[test]
    fn polls_again_while_the_future_wakes_itself() {
        let mut f = std::pin::pin!(Eager::new(SelfWaking(10)));
        let mut cx = Context::from_waker(Waker::noop());
        assert!(f.as_mut().poll(&mut cx).is_ready());
    }

    #[test]
    fn yields_after_its_rounds_and_still_finishes() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        // Longer than one turn's rounds: it must yield (waking its task) and be polled on.
        rt.block_on(Eager::new(SelfWaking(10 * ROUNDS)));
    }

    #[test]
    fn a_wake_from_outside_reaches_the_task() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        // A timer fires from the runtime's driver, outside our poll.
        rt.block_on(Eager::new(async {
            tokio::time::sleep(std::time::Duration::from_millis(5)).await
        }));
    }
}
