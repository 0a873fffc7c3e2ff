// Closing the tab (or leaving the page) stops that page's background work on the server.
window.addEventListener("pagehide", function () {
  var el = document.getElementById("session-id");
  if (el && navigator.sendBeacon) {
    navigator.sendBeacon("/_stickslip/close", el.getAttribute("data-session"));
  }
});
