
(function(){
  const s = document.getElementById('status');
  const messages = [];
  window.viewerFail = function(msg){
    messages.push(String(msg)); s.dataset.errors = messages.length;
    s.dataset.errorMessages = messages.join(' | ');
  };
  window.addEventListener('error', e => viewerFail(e.message || 'resource failed'), true);
  window.addEventListener('unhandledrejection', e => viewerFail(e.reason));
  const original = console.error.bind(console);
  console.error = (...a) => { viewerFail(a.join(' ')); original(...a); };
})();
