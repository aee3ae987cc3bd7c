// @ts-check
// Signing in, the same on every page: the token form (kept in this browser), "forget", who is signed in,
// and what happens to a token the server refuses: the page reads on without it (where the server lets
// anyone read) and says so beside the token box, until another token is given or this one is forgotten.

import { $, api, fieldError, session } from "./common.js";

// Mount the form; ``changed(me)`` runs after every change of token (given, forgotten, refused), with the
// person the server now knows (null: nobody). Returns ``refreshMe``: ask the server who the token is.
/** @param {(me: any) => Promise<void>} [changed] */
export function mountSignin(changed = async (_me) => {}) {
  let me = null;
  let problem = ""; // the token could not be checked (not refused: the server did not answer)
  let checking = false; // asking /api/me: a refusal it meets is its own answer, not a change to announce

  function say() {
    const who = $("who");
    who.textContent = me ? `${me.name} (${me.role})` : "not signed in: reads only";
    who.title = who.textContent;
    const why = session.refused;
    fieldError("token-error", why ? `token refused (${why}): reading without it; enter another or forget it` : problem);
    $("token-error").title = $("token-error").textContent;
  }

  async function refreshMe() {
    me = null;
    problem = "";
    if (session.usable) {
      checking = true;
      try {
        me = await api("/api/me");
      } catch (err) {
        if (!session.refused) problem = `could not check the token: ${err.message}`;
      } finally {
        checking = false;
      }
    }
    await shareWithPictures(me);
    say();
    return me;
  }

  // The pictures (<img>, which cannot send a token) read as the person signed in through a cookie the
  // server sets for a checked token, and forgets with the token.
  async function shareWithPictures(who) {
    try {
      await fetch("/api/session", { method: who ? "PUT" : "DELETE", headers: who ? session.headers() : {} });
    } catch (_) { /* the server did not answer: the reads below will say so */ }
  }

  // A read elsewhere on the page found the token refused: say so at once.
  document.addEventListener("wcv-token-refused", () => {
    me = null;
    shareWithPictures(null);
    say();
    if (!checking) changed(null);
  });

  $("token-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    session.token = $("token").value.trim();
    $("token").value = "";
    await changed(await refreshMe());
  });
  $("forget")?.addEventListener("click", async () => {
    session.token = "";
    await changed(await refreshMe());
  });
  return refreshMe;
}
