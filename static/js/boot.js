// Loaded before everything else: plotly.js arrives asynchronously, and pages wait for it with
// `await window.plotlyReady` only when they draw.
window.plotlyReady = new Promise((resolve, reject) => {
  const script = document.createElement("script");
  script.src = "/vendor/plotly.min.js";
  script.async = true;
  script.onload = resolve;
  script.onerror = () => reject(new Error("plotly.js could not be loaded"));
  document.head.append(script);
});
